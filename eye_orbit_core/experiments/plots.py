"""The experiments' plots (PNG, matplotlib's Agg backend: no display needed)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..movements import speed  # noqa: E402
from ..saccade import main_sequence_duration  # noqa: E402
from .report import peak_velocity_band  # noqa: E402


def material_curve(stretch, stress, path, title):
    """Nominal fibre stress (Pa) against stretch."""
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(stretch, stress, "o-")
    ax.set_xlabel("fibre stretch (-)")
    ax.set_ylabel("nominal fibre stress (Pa)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def runs(series_by_label, path, title):
    fig, ax = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    for label, s in series_by_label.items():
        ax[0].plot(s["t"] * 1e3, np.degrees(s["fick"][:, 0]), label=label)
        ax[1].plot(s["t"] * 1e3, np.degrees(s["fick"][:, 1]), label=label)
    ax[0].set_ylabel("horizontal: yaw (deg)")
    ax[1].set_ylabel("vertical: pitch (deg)")
    ax[1].set_xlabel("time (ms)")
    ax[0].set_title(title)
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def saccade(series, result, path):
    t = series["t"] * 1e3
    fig, ax = plt.subplots(4, 1, figsize=(6, 9), sharex=True)
    for i, name in enumerate(("yaw", "pitch", "roll")):
        ax[0].plot(t, np.degrees(series["fick"][:, i]), label=name)
    ax[0].set_ylabel("Fick angle (deg)")
    ax[0].legend()
    ax[1].plot(t, np.degrees(speed(series["t"], series["line_of_sight"])))
    ax[1].set_ylabel("gaze speed (deg/s)")
    for m, v in series["tension"].items():
        ax[2].plot(t, v, label=m)
    ax[2].set_ylabel("tension (N)")
    ax[2].legend(ncol=4)
    for m, v in series["activation"].items():
        ax[3].plot(t, v, label=m)
    ax[3].set_ylabel("activation (-)")
    ax[3].set_xlabel("time (ms)")
    ax[0].set_title(f"saccade, {result['model']} / {result['parameter_set']}: "
                    f"{result['amplitude_deg']:.1f} deg, {result['peak_velocity_deg_s']:.0f} deg/s"
                    + (f" (stopped at {result['stopped']['t_s'] * 1e3:.0f} ms)" if result.get("stopped") else ""))
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def forced_duction(result, path):
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for side in ("nasal", "temporal"):
        c = result[side]["force_rotation_curve"]
        ax.plot([abs(p["rotation_deg"]) for p in c], [p["force_N"] * 1e3 for p in c], "o-", label=side)
    ax.set_xlabel("rotation (deg)")
    ax.set_ylabel("limbal force (mN)")
    ax.set_title(f"forced duction, {result['model']} / {result['parameter_set']}")
    ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main_sequence(result, path):
    a = np.linspace(3, 32, 60)
    band = np.array([peak_velocity_band(x) for x in a])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    ax1.fill_between(a, band[:, 0], band[:, 1], color="0.85", label="human (Bahill 1975, Baloh 1975)")
    ax2.plot(a, main_sequence_duration(a) * 1e3, "k--", label="human: 2.2 ms/deg A + 21 ms")
    for d, mk in zip(("right", "left", "up", "down"), "o^sv"):
        cs = [c for c in result["cases"] if c["direction"] == d and "error" not in c]
        if cs:
            ax1.plot([c["amplitude_deg"] for c in cs], [c["peak_velocity_deg_s"] for c in cs], mk + "-", label=d)
            ax2.plot([c["amplitude_deg"] for c in cs], [c["duration_ms"] or np.nan for c in cs], mk + "-", label=d)
    ax1.set_xlabel("amplitude (deg)")
    ax1.set_ylabel("peak velocity (deg/s)")
    ax2.set_xlabel("amplitude (deg)")
    ax2.set_ylabel("duration (ms, 5 % of peak speed)")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("main sequence")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
