"""Packaging checks: package.xml, setup files, package data, the pip/venv install and the colcon
install (the repo's own; test_workspace_install.py builds fresh copies, slow).

The colcon checks need `scripts/setup.sh` (run by `make test`) to have built install/.
Outside CI they are skipped when install/ is missing; with CI set they fail instead.
"""
import configparser
import importlib.metadata
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = 'eye_orbit_ros'
INSTALL = ROOT / 'install' / PKG
INSTALLED_EXE = INSTALL / 'lib' / PKG / 'eye-orbit'

REQUIRED_EXEC_DEPENDS = {
    'rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'diagnostic_msgs',
    'visualization_msgs', 'std_srvs', 'rosgraph_msgs',
}


def in_ci():
    return os.environ.get('CI', '').strip().lower() not in ('', '0', 'false', 'no')


def require(path, what):
    """Skip (locally) or fail (in CI) when a build product is missing."""
    if path.exists():
        return
    msg = (f'{what} missing: {path} (run `make test` or scripts/setup.sh, '
           'which build it with colcon)')
    if in_ci():
        pytest.fail(msg + ' -- in CI the set-up must have built it')
    pytest.skip(msg)


def run(cmd, **kw):
    kw.setdefault('capture_output', True)
    kw.setdefault('text', True)
    kw.setdefault('timeout', 120)
    return subprocess.run(cmd, **kw)


# ---------------------------------------------------------------- package.xml / setup


@pytest.fixture(scope='module')
def package_xml():
    return ET.parse(ROOT / 'package.xml').getroot()


def test_package_xml_agrees_with_setup_py(package_xml):
    """colcon reads package.xml, setuptools setup.py: the two must describe the same package."""
    r = run([sys.executable, 'setup.py', '--name', '--version', '--license', '--maintainer',
             '--maintainer-email'], cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    name, version, license_, maintainer, email = r.stdout.split('\n')[:5]
    assert package_xml.tag == 'package' and package_xml.get('format') == '3'
    assert package_xml.findtext('name') == name == PKG
    assert package_xml.findtext('version') == version
    assert package_xml.findtext('license') == license_
    maint = package_xml.find('maintainer')
    assert maint is not None and maint.text.strip() == maintainer and maint.get('email') == email
    assert package_xml.findtext('export/build_type') == 'ament_python'


def test_package_xml_dependencies(package_xml):
    exec_deps = {e.text.strip() for e in package_xml.findall('exec_depend')}
    missing = REQUIRED_EXEC_DEPENDS - exec_deps
    assert not missing, f'package.xml lacks exec_depend on {sorted(missing)}'
    test_deps = {e.text.strip() for e in package_xml.findall('test_depend')}
    assert 'python3-pytest' in test_deps


def test_versions_agree(package_xml):
    m = re.search(r"version\s*=\s*['\"]([^'\"]+)['\"]", (ROOT / 'setup.py').read_text())
    assert m, 'no version= in setup.py'
    assert m.group(1) == package_xml.findtext('version')


def test_setup_cfg_puts_scripts_in_colcon_layout():
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(ROOT / 'setup.cfg')
    assert cfg.get('develop', 'script_dir') == f'$base/lib/{PKG}'
    assert cfg.get('install', 'install_scripts') == f'$base/lib/{PKG}'


def test_ament_resource_marker_exists():
    assert (ROOT / 'resource' / PKG).is_file()


def test_requirements_are_exact_pins():
    bad = []
    for line in (ROOT / 'requirements.txt').read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if line and not re.fullmatch(r'[A-Za-z0-9_.\-]+(\[[A-Za-z0-9_,\-]+\])?==[A-Za-z0-9_.+\-]+', line):
            bad.append(line)
    assert not bad, f'not exact pins: {bad}'


# ---------------------------------------------------------------- package data


def test_parameter_sets_are_package_data_linked_to_config():
    """config/ is the one place the sets are edited; the package reaches it through a link
    (a build copies through it), so nothing is duplicated in git."""
    link = ROOT / 'eye_orbit_core' / 'data' / 'config'
    assert link.is_symlink() and os.readlink(link) == '../../config', link
    from eye_orbit_core import config
    assert config.CONFIG_DIR.resolve() == (ROOT / 'config').resolve()
    assert config.known_sets() == sorted(p.stem for p in (ROOT / 'config').glob('*.yaml'))


def test_unknown_parameter_set_names_the_known_ones():
    from eye_orbit_core import config
    with pytest.raises(config.ConfigError, match=r"unknown parameter set 'nope'; known: calibrated, seed"):
        config.load('nope')


# ---------------------------------------------------------------- pip / venv install


def test_core_imports_without_ros(tmp_path):
    # cwd outside the repo, so this imports the installed (editable) package, not ./
    code = ("import sys; import eye_orbit_core, eye_orbit_core.cli; "
            "bad = sorted(m for m in sys.modules if m.startswith('rclpy')); "
            "assert not bad, bad; assert callable(eye_orbit_core.cli.main)")
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    r = run([sys.executable, '-c', code], cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr


def test_installed_package_loads_its_data(tmp_path):
    """The interpreter's own install (editable in the project venv) finds the parameter sets and
    the coarse mesh from outside the repo."""
    code = ("from eye_orbit_core import config, mesh_io; "
            "[config.load(n) for n in ('calibrated', 'seed')]; "
            "assert len(mesh_io.load('coarse').nodes) > 0")
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    r = run([sys.executable, '-c', code], cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr


def test_console_script_entry_point():
    try:
        dist = importlib.metadata.distribution(PKG)
    except importlib.metadata.PackageNotFoundError:
        if in_ci():
            pytest.fail(f'{PKG} is not installed in {sys.prefix} (pip install -e . in setup.sh)')
        pytest.skip(f'{PKG} not installed in this interpreter ({sys.executable})')
    eps = {ep.name: ep.value for ep in dist.entry_points if ep.group == 'console_scripts'}
    assert eps.get('eye-orbit') == 'eye_orbit_core.cli:main'
    venv_exe = Path(sys.executable).parent / 'eye-orbit'
    if sys.prefix != sys.base_prefix:  # running in a venv: pip put the script beside python
        assert venv_exe.is_file(), f'{venv_exe} missing'
        r = run([str(venv_exe), '--help'], cwd=ROOT)
        assert r.returncode == 0, r.stdout + r.stderr


# ---------------------------------------------------------------- colcon install


def test_colcon_executable_exists_and_uses_venv_python():
    require(INSTALLED_EXE, 'colcon-installed executable')
    assert os.access(INSTALLED_EXE, os.X_OK)
    shebang = INSTALLED_EXE.read_text().splitlines()[0]
    assert shebang.startswith('#!'), shebang
    interp = shebang[2:].split()[0]
    r = run([interp, '-c', 'import numpy, scipy'])
    assert r.returncode == 0, f'{interp} (shebang) cannot import numpy/scipy: {r.stderr}'


def test_colcon_executable_help_runs():
    require(INSTALLED_EXE, 'colcon-installed executable')
    r = run([str(INSTALLED_EXE), '--help'], cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip(), 'eye-orbit --help printed nothing'


def test_colcon_executable_help_runs_in_sourced_workspace():
    """As `ros2 run` would find it: after sourcing install/setup.bash."""
    setup_bash = ROOT / 'install' / 'setup.bash'
    require(setup_bash, 'colcon workspace setup.bash')
    r = run(['bash', '-c', f'source "{setup_bash}" && exec "{INSTALLED_EXE}" --help'],
            cwd='/')
    assert r.returncode == 0, r.stdout + r.stderr


def test_colcon_install_registers_package():
    require(INSTALL, 'colcon install of the package')
    marker = INSTALL / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG
    assert marker.exists(), f'{marker} missing: ament index will not find {PKG}'
    installed_xml = INSTALL / 'share' / PKG / 'package.xml'
    assert installed_xml.exists()
    assert ET.parse(installed_xml).getroot().findtext('name') == PKG
