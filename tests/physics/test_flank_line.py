"""A flank's contact along its face (flank_line): the pieces, the loaded intervals, the integral."""

from pathlib import Path

import numpy as np
import pytest

from rackqc.domain.product import read_product
from rackqc.physics.multibody.contact import (
    CHORD_FACET_MM,
    RACK_PINION_STIFFNESS_N_PER_MM,
    REACH_ROLL,
    flank_stiffness,
    penetration_gradient,
)
from rackqc.physics.multibody.equilibrium import ROLL, THETA, S, W, balance, contact_set, contact_state, flank_pose
from rackqc.physics.multibody.flank_line import face_pieces, loaded_intervals
from rackqc.physics.multibody.pinion_surface import pinion_flanks
from rackqc.physics.multibody.rack_flanks import rack_flank_planes
from rackqc.sample_data.racks import scattered_rack

PRODUCT = read_product(Path(__file__).parents[1] / "data" / "products" / "RP7-M20.toml")
FLANKS = pinion_flanks(PRODUCT)
K_FLANK = flank_stiffness(RACK_PINION_STIFFNESS_N_PER_MM, PRODUCT.rack.face_width_mm, CHORD_FACET_MM)


#: Two to three times production scatter, so that the flanks meet their planes in every way.
WIDE_SCATTER = {"HELIX": 0.02, "PRESS": 0.1, "PITCH": 4.0, "OVERBALL": 0.004}


def _rack(seed):
    return scattered_rack(PRODUCT, np.random.default_rng(seed), WIDE_SCATTER)


def _flanks_at(seed, compression_mm=-2e-3):
    """Flanks at random poses pressed a little into the planes of a scattered rack."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-20, 20, 12)
    pose = np.zeros((s.size, 4))
    pose[:, W] = compression_mm
    pose[:, ROLL] = rng.normal(0, 2e-4, s.size)
    pose[:, THETA] = s / FLANKS.pitch_radius_mm + rng.normal(0, 1e-4, s.size)
    pose[:, S] = s
    contacts = contact_set(rack_flank_planes(PRODUCT, _rack(seed)), FLANKS, pose, 12, K_FLANK)
    return contacts, pose, flank_pose(contacts, pose)


def test_along_the_face_depth_is_linear_on_the_active_profile_concave_on_the_edges_and_smooth_at_the_joins():
    _, _, at = _flanks_at(1)
    pieces = face_pieces(FLANKS, at)
    length = pieces[..., 1] - pieces[..., 0]
    x = pieces[..., :1] + length[..., None] * np.linspace(0.0, 1.0, 41)
    delta, slope, *_ = at.at(FLANKS, x.reshape(x.shape[0], -1))
    delta, slope = delta.reshape(x.shape), slope.reshape(x.shape)
    second = delta[..., 2:] - 2 * delta[..., 1:-1] + delta[..., :-2]
    used = length > 1e-3
    assert np.abs(second[:, 1][used[:, 1]]).max() < 1e-13      # a straight contact line
    assert second[:, [0, 2]][used[:, [0, 2]]].max() < 1e-13    # the edge helices turn away
    assert (second[:, [0, 2]][used[:, [0, 2]]] < -1e-9).any()
    # The slope formula is dδ/dx (envelope), and it does not jump where a piece meets the next.
    flat = x.reshape(x.shape[0], -1)
    numeric = ((at.at(FLANKS, flat + 1e-5)[0] - at.at(FLANKS, flat - 1e-5)[0]) / 2e-5).reshape(x.shape)
    inner = used[..., None] & (np.arange(41) > 0) & (np.arange(41) < 40)
    assert slope[inner] == pytest.approx(numeric[inner], abs=1e-8)
    for first in (0, 1):                                     # form edge | active | tip edge
        a, b = pieces[:, first], pieces[:, first + 1]
        join = np.where(np.abs(a[:, 1] - b[:, 0]) < np.abs(a[:, 0] - b[:, 1]), a[:, 1], a[:, 0])
        inside = used[:, first] & used[:, first + 1] & (np.abs(join) < 10.9)
        assert inside.sum() > 3
        below, above = (at.at(FLANKS, join + h)[1][inside] for h in (-1e-9, 1e-9))
        assert below == pytest.approx(above, abs=1e-9)


def test_the_loaded_intervals_are_where_the_flank_is_inside_its_plane():
    _, _, at = _flanks_at(2)
    pieces = face_pieces(FLANKS, at)
    loaded = loaded_intervals(FLANKS, at, pieces)
    left, right = loaded[..., 0], loaded[..., 1]
    assert (right > left).sum() > 20
    d_left, d_right = (at.at(FLANKS, e)[0] for e in (left, right))
    # An end inside its piece is a root; one on the piece's end may be loaded.
    for end, depth in ((left, d_left), (right, d_right)):
        inside = (right > left) & (end > pieces[..., 0] + 1e-9) & (end < pieces[..., 1] - 1e-9)
        assert inside.sum() > 10
        assert np.abs(depth[inside]).max() < 1e-12
    x = left[..., None] + (right - left)[..., None] * np.linspace(0.01, 0.99, 25)
    inner = at.at(FLANKS, x.reshape(x.shape[0], -1))[0].reshape(x.shape)
    assert inner[right > left].min() > 0.0
    # Just outside a loaded interval (still on its piece), or anywhere on an unloaded piece: out of contact.
    for outside, shift in ((left, -1e-4), (right, 1e-4)):
        probe = outside + shift
        on_piece = (right > left) & (probe > pieces[..., 0]) & (probe < pieces[..., 1])
        assert at.at(FLANKS, probe)[0][on_piece].max() < 0.0
    empty = (right == left) & (pieces[..., 1] - pieces[..., 0] > 1e-3)
    x = pieces[..., :1] + (pieces[..., 1] - pieces[..., 0])[..., None] * np.linspace(0, 1, 25)
    depth = at.at(FLANKS, x.reshape(x.shape[0], -1))[0].reshape(x.shape)
    assert depth[empty].max() <= 0.0


@pytest.mark.parametrize("seed, compression_mm", [(3, -2e-3), (4, -1e-5), (5, 5e-4)])
def test_the_gauss_nodes_integrate_the_line_load_as_a_fine_sampling_of_the_face_does(seed, compression_mm):
    """Force and moments of the line load (K_flank / b) δ(x) integrated by 4 nodes per loaded
    interval against 40,000 midpoint strips across the pieces' stretch of the face: the same
    within 1e-5, where 64 strips (the old sampling) are off by more than 1e-3."""
    contacts, pose, at = _flanks_at(seed, compression_mm)
    free = (W, ROLL, THETA)
    residual, _ = balance(contacts, contact_state(contacts, FLANKS, pose, 1.0), pose, free, 0.0, 0.0)

    def sampled(n):
        x = np.broadcast_to((np.arange(n) + 0.5) / n * 22.0 - 11.0, (contacts.row.size, n))
        delta, _, _, y, z, u = at.at(FLANKS, x)
        # Within reach: from where the form edge turns back to REACH_ROLL past the tip (flank_line).
        reach = (u >= FLANKS.form_edge_end_roll) & (u <= FLANKS.roll_max + REACH_ROLL)
        force = np.where(reach, contacts.stiffness[:, None] * 22.0 / n * np.maximum(delta, 0.0), 0.0)
        grad = penetration_gradient(FLANKS, at.normal_x[:, None], at.normal_y[:, None], at.normal_z[:, None], x, y,
                                    z, at.yoke_mm[:, None])
        return np.stack([np.bincount(contacts.row, (force * np.broadcast_to(grad[c], x.shape)).sum(axis=1),
                                     pose.shape[0]) for c in free], axis=1)

    fine = sampled(40_000)
    assert np.abs(fine).max() > 100.0                       # something is loaded
    scale = np.abs(fine).max(axis=0)
    assert (np.abs(residual - fine).max(axis=0) < 1e-5 * scale).all()
    assert np.abs(sampled(64) - fine).max(axis=0).max() > 1e-3 * scale.min()
