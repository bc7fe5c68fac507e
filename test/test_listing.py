"""Listing's law (eye_orbit_core/listing.py) against closed forms: no torsion by construction,
the false torsion of oblique gaze in Fick coordinates, round trips."""
import numpy as np
import pytest

from eye_orbit_core.gaze import fick_angles, fick_matrix, line_of_sight
from eye_orbit_core.listing import (fick_of_listing, fick_torsion, line_of_sight_of, listing_fick, listing_fick_roll,
                                    listing_rotation, torsion)
from eye_orbit_core.rigid import exp_so3, log_so3

from conftest import random_rotation

GRID = [(y, p) for y in np.radians([-30, -20, 0, 10, 20, 30]) for p in np.radians([-25, -20, 0, 15, 20, 25])]


def test_listing_rotation_points_the_line_of_sight_and_has_its_axis_in_listings_plane():
    for yaw, pitch in GRID:
        R = listing_rotation(yaw, pitch)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-14) and np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(line_of_sight(R), line_of_sight_of(yaw, pitch), atol=1e-14)
        assert np.allclose(line_of_sight(R), fick_matrix(yaw, pitch, 0.0)[:, 0], atol=1e-14)
        assert abs(log_so3(R)[0]) < 1e-14 and abs(torsion(R)) < 1e-14
        # the angle of the rotation is the angle between the primary and the target line of sight
        assert np.isclose(np.linalg.norm(log_so3(R)), np.arccos(np.cos(yaw) * np.cos(pitch)), atol=1e-12)


def test_pure_horizontal_and_vertical_gaze_have_no_fick_roll():
    for a in np.radians([-30, -12.5, 0, 7, 25]):
        for yaw, pitch in ((a, 0.0), (0.0, a)):
            assert listing_fick_roll(yaw, pitch) == 0.0
            assert np.allclose(fick_of_listing(yaw, pitch), (yaw, pitch, 0.0), atol=1e-14)
            # there a Fick rotation is about a single axis (z or y), so it obeys Listing's law
            assert abs(fick_torsion(yaw, pitch, 0.0)) < 1e-15


def test_oblique_gaze_has_the_false_torsion_of_fick_coordinates():
    # tan(roll/2) = tan(yaw/2) tan(pitch/2); e.g. (10, 10) deg -> 0.8771 deg, (20, 20) -> 3.5616 deg
    assert np.isclose(np.degrees(listing_fick_roll(np.radians(10), np.radians(10))), 0.877097, atol=1e-6)
    assert np.isclose(np.degrees(listing_fick_roll(np.radians(20), np.radians(20))), 3.561642, atol=1e-6)
    for yaw, pitch in GRID:
        assert np.allclose(fick_of_listing(yaw, pitch), listing_fick(yaw, pitch), atol=1e-13)
        # same sign of yaw and pitch: positive roll; opposite: negative
        assert np.sign(listing_fick_roll(yaw, pitch)) == np.sign(yaw * pitch)
        assert abs(fick_torsion(*listing_fick(yaw, pitch))) < 1e-13


def test_torsion_of_a_fick_orientation_without_roll_is_its_closed_form():
    # quaternion of Rz(y) Ry(p): w = cos(y/2) cos(p/2), x = -sin(y/2) sin(p/2)
    for yaw, pitch in GRID:
        w, x = np.cos(yaw / 2) * np.cos(pitch / 2), -np.sin(yaw / 2) * np.sin(pitch / 2)
        s = np.sqrt(1.0 - w * w)
        expected = 0.0 if s == 0 else 2.0 * np.arctan2(s, w) * x / s
        assert np.isclose(fick_torsion(yaw, pitch, 0.0), expected, atol=1e-13)


def test_torsion_is_the_roll_added_about_the_line_of_sight(rng):
    # a Listing orientation L (angle theta from primary) turned by a small psi about its own line of
    # sight: torsion = psi (theta/2) / tan(theta/2) to first order (x . J_l^-1(theta n) L e_x);
    # exactly psi at primary
    for yaw, pitch in GRID:
        L = listing_rotation(yaw, pitch)
        theta = np.arccos(np.cos(yaw) * np.cos(pitch))
        gain = 1.0 if theta == 0 else (theta / 2) / np.tan(theta / 2)
        for psi in (-1e-6, 1e-6):
            R = exp_so3(psi * line_of_sight(L)) @ L
            assert np.allclose(line_of_sight(R), line_of_sight(L), atol=1e-14)
            assert np.isclose(torsion(R) / psi, gain, rtol=1e-5)
    assert np.isclose(torsion(exp_so3(np.array([0.03, 0, 0]))), 0.03, atol=1e-15)
    # against another primary position: the torsion of P itself is zero, of a roll about P e_x the roll
    P = random_rotation(rng)
    assert abs(torsion(P, primary=P)) < 1e-12
    assert np.isclose(torsion(exp_so3(0.05 * P[:, 0]) @ P, primary=P), 0.05, atol=1e-12)


def test_round_trip_fick_listing_fick():
    for yaw, pitch in GRID:
        y, p, r = fick_angles(fick_matrix(*listing_fick(yaw, pitch)))
        assert np.allclose((y, p), (yaw, pitch), atol=1e-13)
        assert np.allclose(fick_matrix(y, p, r), listing_rotation(yaw, pitch), atol=1e-13)


def test_a_line_of_sight_behind_the_eye_is_refused():
    with pytest.raises(ValueError, match="opposite"):
        listing_rotation(np.pi, 0.0)
