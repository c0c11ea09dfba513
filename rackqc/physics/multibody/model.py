"""The lightweight quasi-static multibody model: CMM rack -> bench channels
(docs/physics.md, "Lightweight multibody model"; seed §4; docs/models.md, "Multibody model").

Like :class:`~rackqc.physics.analytical.AnalyticalModel` the object holds
only parameters; ``predict`` returns the same :class:`Prediction`, ``solve``
the :class:`MultibodyResult` with what only this model knows (pinion angle,
per-tooth forces, equilibrium residual).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.physics.analytical import per_space_values
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.interpolate import along_stroke
from rackqc.physics.multibody import solver
from rackqc.physics.multibody.channels import drive_force_N, flank_friction_mu
from rackqc.physics.multibody.contact import CHORD_FACET_MM, RACK_PINION_STIFFNESS_N_PER_MM, flank_stiffness
from rackqc.physics.multibody.equilibrium import (
    FREE,
    ROLL,
    THETA,
    S,
    W,
    balance,
    contact_set,
    contact_state,
    flank_forces,
    spaces_in_reach,
)
from rackqc.physics.multibody.flank_line import legendre
from rackqc.physics.multibody.kernel import balance_kernel, geometry, newton_kernel
from rackqc.physics.multibody.pinion_surface import PinionFlanks, pinion_flanks
from rackqc.physics.multibody.rack_flanks import FlankPlanes, rack_flank_planes
from rackqc.physics.multibody.solver import newton
from rackqc.physics.prediction import Prediction
from rackqc.physics.roll import BENCH_ROLL_PER_BODY_ROLL

_UM_PER_MM = 1000.0

#: What an engineer reads next to a multibody roll trace (docs/models.md, "Roll on production
#: racks"; the figures there are from docs/img/multibody_production_roll.py). Plain text.
ROLL_EXPLANATION = (
    "The multibody roll contains the analytical roll (the difference between the left and right "
    "helix angle of each tooth space) and adds what the seed calls the rack bar movements within "
    "two consecutive rack vanes: pitch and over-ball deviations leave the rack resting on only a "
    "few tooth flanks, and while the pinion hands the load from one tooth space to the next the "
    "rack rocks about its axis until the contacts balance again. "
    "Those hand-overs are the narrow spikes; on production racks they make the multibody roll "
    "1.2 to 1.9 times the analytical one peak to peak, and pitch and over-ball scatter alone "
    "give 0.04 to 0.09 deg where the analytical model gives none. "
    "They are not numerical: Gauss nodes, solver tolerance, starting point and stroke step change "
    "the trace by less than 0.0001 deg. "
    "Their width is set by the mesh stiffness: the default mesh is nearly rigid, so each hand-over "
    "takes a few tenths of a millimetre of stroke; real teeth also bend, which spreads each "
    "spike wider and makes it lower, so a measured trace should look smoother than this one. "
    "Whether the bench shows these spikes, and how wide, is what measured roll traces will decide."
)
#: Rack positions per batch. The cost per call of a Newton evaluation (~0.8 ms with numpy's
#: balances) is paid once per batch, so one batch per pass is cheapest: with numpy a run's
#: 1,500 positions cost 0.28 s in one batch, 0.50 s in six of 256 (docs/models.md, "Cost").
CHUNK_POSITIONS = 4096
#: Passes along the stroke: every 16th position from the analytical start, then every 4th and
#: the rest warm-started from those solved (MultibodyModel._along_stroke).
WARM_STRIDES = (16, 4, 1)
#: Newton step caps per coordinate (w mm, φ rad, θ rad, s mm): a few µm of
#: penetration each, so a step never jumps far past a change of contact set.
_STEP_CAP = np.array([5e-3, 5e-4, 5e-4, 5e-3])
#: How Newton is run (MultibodyModel's ``kernel``): all compiled, the balances compiled, numpy.
KERNELS = ("numba", "balances", "numpy")


@dataclass(eq=False)
class _Solved:
    """Equilibria at some rack positions, arrays (n, ...): poses (n, 4), flank forces (n, z, 2),
    drive load, potential, residual (n, 3), iterations, converged, and the analytical start
    poses (n, 4) (start_poses, before any warm start's correction)."""

    pose: np.ndarray
    tooth: np.ndarray
    drive_load: np.ndarray
    energy: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    start: np.ndarray

    def __iter__(self):
        return iter(getattr(self, f.name) for f in fields(self))

    def __getitem__(self, index):
        return tuple(self)[index]

    @classmethod
    def empty_like(cls, part: "_Solved", n: int) -> "_Solved":
        return cls(*(np.zeros((n,) + a.shape[1:], dtype=a.dtype) for a in part))

    def put(self, rows: np.ndarray, part: "_Solved") -> None:
        for mine, theirs in zip(self, part):
            mine[rows] = theirs


@dataclass(frozen=True, eq=False)
class MultibodyResult:
    """One bench run as the multibody model sees it, arrays per sample (n_samples, ...).

    prediction: the bench channels (:class:`Prediction`, per_space None).
    rack_position_mm: rack position s (imposed in the rack drive, solved in the pinion drive).
    pinion_angle_deg: pinion angle θ, deg, zero where pinion tooth 0 is centred in
        the middle space; grows by 360° per ``travel_per_rev_mm`` of s.
    transmission_error_um: r_p θ - (s - y_ref), µm on the pitch circle: how far the
        pinion leads the rigid perfect mesh (y_ref: the middle space's position).
    tooth_force_N (n_samples, z, 2): normal force on each pinion tooth's flank
        facing -y (meets the rack's L flanks) and +y (R flanks), N.
    normal_force_N: sum of all contact normal forces, N.
    yoke_force_N: yoke spring force, preload + rate · yoke travel, N.
    mesh_drive_N: the conservative part of the drive load, N: what the drive must
        push against the mesh and yoke potential to move s on (∂U/∂s in the rack
        drive, ∂U/∂θ / r_p in the pinion drive); friction comes on top.
    potential_Nmm: the potential U at equilibrium, N·mm: elastic energy of the
        contacts plus the yoke spring's work from the rigid perfect mesh (w = 0).
    residual (n_samples, 3): equilibrium residual ∂U/∂q in the free coordinates
        (w: N; φ, θ: N·mm; s: N), the convergence diagnostic.
    iterations: Newton iterations of the sample's position.
    converged: the residual met the tolerance (the channels are NaN where not).
    """

    prediction: Prediction
    rack_position_mm: np.ndarray
    pinion_angle_deg: np.ndarray
    transmission_error_um: np.ndarray
    tooth_force_N: np.ndarray
    normal_force_N: np.ndarray
    yoke_force_N: np.ndarray
    mesh_drive_N: np.ndarray
    potential_Nmm: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


class MultibodyModel:
    """Quasi-static rack-pinion-yoke equilibrium for one product (seed §4).

    nodes: Gauss nodes on each loaded interval of each flank piece, the one
    discretisation along the face (flank_line: the face is not sampled; 2 already
    integrate the active profile exactly, 4 the edges within 0.01 %,
    docs/models.md). exponent: a of K δ^a. stiffness_N_per_mm: the seed's K
    (Table 2), read per node of facets of facet_size_mm along the contact, as
    RecurDyn applies it: a flank pressed evenly along its face width b is
    K b / h stiff (:attr:`flank_stiffness_N_per_mm`). The default facet is the
    coarsest flat one that follows the pinion's involute within 1 µm
    (contact.CHORD_FACET_MM); None reads K as that of one whole flank
    (docs/models.md, "Seed benchmark").
    tip_diameter_mm, form_diameter_mm: the pinion's active profile
    (:func:`pinion_flanks` has the defaults). mesh_mu_flank:
    Coulomb coefficient on the flank normal forces; None converts the
    product's mesh_mu (:func:`flank_friction_mu`). tolerance: equilibrium
    residual, relative to the preload (N) and preload · r_p (N·mm).
    warm_strides, chunk_positions, kernel: how the positions are solved, not what
    (WARM_STRIDES, CHUNK_POSITIONS; kernel "numba" runs Newton, its line search and the state
    at the solution compiled, kernel.newton_kernel; "balances" compiles Newton's balances alone,
    kernel.balance_kernel, with solver.newton and the state at the solution in numpy, as before
    issue 15 part 4; "numpy" is the reference, equilibrium.py throughout); ``(1,), 256, "numpy"``
    is the solver before it was made faster, kept for benchmarks/bench_multibody.py.
    """

    #: Bumped when a change of the code changes the predictions (compute recomputes them).
    #: 2: the line load integrated along the face (flank_line), K per node of chord facets.
    REVISION = 2

    def __init__(self, product: Product, nodes: int = 4, exponent: float = 1.0,
                 stiffness_N_per_mm: float = RACK_PINION_STIFFNESS_N_PER_MM,
                 facet_size_mm: float | None = CHORD_FACET_MM,
                 tip_diameter_mm: float | None = None, form_diameter_mm: float | None = None,
                 mesh_mu_flank: float | None = None, tolerance: float = 1e-6, max_iterations: int = 40,
                 warm_strides: tuple[int, ...] = WARM_STRIDES, chunk_positions: int = CHUNK_POSITIONS,
                 kernel: str = "numba"):
        self.product = product
        self.nodes = nodes
        self.exponent = exponent
        self.stiffness_N_per_mm = stiffness_N_per_mm
        self.facet_size_mm = facet_size_mm
        self.tip_diameter_mm = tip_diameter_mm
        self.form_diameter_mm = form_diameter_mm
        self.mesh_mu_flank = mesh_mu_flank
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        if not warm_strides or warm_strides[-1] != 1:
            raise ValueError(f"warm_strides must end with 1 (every position solved), got {warm_strides}")
        self.warm_strides = tuple(warm_strides)
        self.chunk_positions = chunk_positions
        if kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {', '.join(map(repr, KERNELS))}, got {kernel!r}")
        self.kernel = kernel
        self._flanks: PinionFlanks | None = None

    @property
    def flank_stiffness_N_per_mm(self) -> float:
        return flank_stiffness(self.stiffness_N_per_mm, self.product.rack.face_width_mm, self.facet_size_mm)

    def flanks(self) -> PinionFlanks:
        # Computed once per model: the undercut point alone is 13 ms, a fifth of a run.
        if self._flanks is None:
            self._flanks = pinion_flanks(self.product, self.tip_diameter_mm, self.form_diameter_mm)
        return self._flanks

    def predict(self, rack: RackGeometry, kin: Kinematics, drive: str = "rack_drive") -> Prediction:
        """Bench channels of one gear set, arrays (n_samples,): yoke µm, roll deg, force N, torque N·m."""
        return self.solve(rack, kin, drive).prediction

    def solve(self, rack: RackGeometry, kin: Kinematics, drive: str = "rack_drive") -> MultibodyResult:
        """Equilibrium at every sample of ``kin`` (see :class:`MultibodyResult`).

        drive "rack_drive": s = kin.rack_position_mm imposed, θ free;
        "pinion_drive": θ imposed, s free. The bench's pinion-angle zero is
        arbitrary, so the imposed θ is the nominal one of kin.rack_position_mm
        (which Kinematics.pinion_drive derives from its angle). Samples at the
        same position share one solution: without friction in the equilibrium
        the two strokes meet the same state, and friction is applied after.
        NaN outside the measured spaces [y_1, y_N], where a space within reach
        lacks a CMM value, or where Newton did not converge.
        """
        if drive not in FREE:
            raise ValueError(f"drive must be one of {sorted(FREE)}, got {drive!r}")
        flanks = self.flanks()
        planes = rack_flank_planes(self.product, rack)
        s_unique, back = np.unique(np.asarray(kin.rack_position_mm, dtype=float), return_inverse=True)
        solved = self._along_stroke(planes, flanks, rack, s_unique, drive)
        pose, tooth, drive_load, energy, residual, iterations, converged = (v[back] for v in solved[:7])
        for values in (pose, tooth, drive_load, energy):
            values[~converged] = np.nan
        return self._result(pose, tooth, drive_load, energy, residual, iterations, converged,
                            planes.position_mm[planes.position_mm.size // 2], kin.direction, flanks)

    def _along_stroke(self, planes: FlankPlanes, flanks: PinionFlanks, rack: RackGeometry,
                      s_nominal: np.ndarray, drive: str) -> _Solved:
        """The equilibria at sorted rack positions s_nominal (n,), pass by pass (WARM_STRIDES).

        Each pass solves every stride-th position not yet solved, starting from the
        analytical start plus the correction Newton made at the positions already solved,
        interpolated along the stroke (the pose varies smoothly between contact-set changes,
        so a warm start needs 2-3 iterations where the analytical one needs 9). The result
        does not depend on the start wherever the equilibrium is unique, which it is at all
        but a few positions of a stiff rocking rack (docs/models.md, "Equilibrium and solver").
        """
        n = s_nominal.size
        solved = None
        done = np.zeros(n, dtype=bool)
        correction = np.zeros((n, 4))
        free = list(FREE[drive])
        for stride in self.warm_strides:
            now = np.flatnonzero(~done & (np.arange(n) % stride == 0))
            good = np.flatnonzero(done & solved.converged) if solved is not None else []
            if len(good):
                moved = solved.pose[good] - solved.start[good]
                for c in free:
                    correction[now, c] = np.interp(s_nominal[now], s_nominal[good], moved[:, c])
            for k in range(0, now.size, self.chunk_positions):
                rows = now[k:k + self.chunk_positions]
                part = self._equilibria(planes, flanks, rack, s_nominal[rows], drive, correction[rows])
                solved = _Solved.empty_like(part, n) if solved is None else solved
                solved.put(rows, part)
            done[now] = True
        return solved

    def _equilibria(self, planes: FlankPlanes, flanks: PinionFlanks, rack: RackGeometry,
                    s_nominal: np.ndarray, drive: str, correction: np.ndarray | None = None) -> _Solved:
        """The equilibria at rack positions s_nominal (n,), Newton from the start poses
        (start_poses) plus ``correction`` (n, 4)."""
        y = planes.position_mm
        ordered = bool(np.all(np.isfinite(y)) and np.all(np.diff(y) > 0))
        inside = ordered & (s_nominal >= y[0]) & (s_nominal <= y[-1])
        reference = y.size // 2
        start = start_poses(self, planes, flanks, rack, np.where(inside, s_nominal, y[reference]),
                            reference, drive)
        analytical_start = start
        if correction is not None:
            start = start + correction
        contacts = contact_set(planes, flanks, start, reference, self.flank_stiffness_N_per_mm)
        usable = inside & _reach_is_measured(planes, flanks, start[:, S])
        free = FREE[drive]
        if self.kernel == "numba":
            return self._compiled(flanks, contacts, start, analytical_start, usable, drive)
        make = self._kernel_evaluate if self.kernel == "balances" else self._numpy_evaluate
        return self._solved(flanks, contacts, start, analytical_start, usable, drive,
                            make(flanks, contacts, start, free))

    def _compiled(self, flanks: PinionFlanks, contacts, start, analytical_start, usable, drive: str) -> _Solved:
        """Newton and the state at its solutions by kernel.newton_kernel: the iterates of
        :meth:`_solved` with the kernel's balances, without the Python around them."""
        free, driven = FREE[drive], _driven(drive)
        yoke = self.product.yoke
        xi, wi = legendre(self.nodes)
        # contact_set lists the flanks position by position: position p's are first[p]:first[p + 1].
        first = np.searchsorted(contacts.row, np.arange(start.shape[0] + 1))
        pose, residual, iterations, converged, forces, load, energy = newton_kernel(
            geometry(flanks), first, contacts.normal_x, contacts.normal_y, contacts.normal_z, contacts.offset,
            contacts.chi_offset, contacts.side, contacts.stiffness, contacts.flank.astype(np.int64), start,
            np.array(free, dtype=np.int64), driven, float(self.exponent), xi, wi, yoke.preload_N,
            yoke.spring_rate_N_per_mm, self._residual_scale(flanks, free), _STEP_CAP[list(free)],
            self.tolerance, self.max_iterations, 2 * flanks.teeth, solver.ARMIJO, solver.HALVINGS, solver.SEARCH_FROM)
        if driven == THETA:
            load = load / flanks.pitch_radius_mm
        return _Solved(pose, forces.reshape(start.shape[0], flanks.teeth, 2), load, energy, residual, iterations,
                       converged & usable, analytical_start)

    def _residual_scale(self, flanks: PinionFlanks, free: tuple) -> np.ndarray:
        """What Newton's tolerance is relative to, per free coordinate: the preload (N) and
        preload · r_p (N·mm)."""
        yoke = self.product.yoke
        moment_scale = yoke.preload_N * flanks.pitch_radius_mm
        return np.array([yoke.preload_N, moment_scale, moment_scale, yoke.preload_N])[list(free)]

    def _kernel_evaluate(self, flanks: PinionFlanks, contacts, start: np.ndarray, free: tuple):
        """Newton's evaluate(q, rows) by the compiled kernel.balance_kernel."""
        yoke = self.product.yoke
        g = geometry(flanks)
        xi, wi = legendre(self.nodes)
        free_index = np.array(free, dtype=np.int64)
        row = contacts.row.astype(np.int64)

        def evaluate(q, rows):
            # Converged positions leave the batch: the kernel skips the flanks of positions
            # without a slot.
            slot = np.full(start.shape[0], -1, dtype=np.int64)
            slot[rows] = np.arange(rows.size)
            pose = start[rows].copy()
            pose[:, free] = q
            return balance_kernel(g, row, contacts.normal_x, contacts.normal_y, contacts.normal_z,
                                  contacts.offset, contacts.chi_offset, contacts.side, contacts.stiffness,
                                  slot, pose, free_index, float(self.exponent), xi, wi, yoke.preload_N,
                                  yoke.spring_rate_N_per_mm)

        return evaluate

    def _numpy_evaluate(self, flanks: PinionFlanks, contacts, start: np.ndarray, free: tuple):
        """Newton's evaluate(q, rows) by equilibrium.contact_state and balance (the reference)."""
        yoke = self.product.yoke
        subset = {"rows": None, "contacts": contacts}

        def evaluate(q, rows):
            # Converged positions leave the batch: keep only the flanks of the others.
            if subset["rows"] is None or not np.array_equal(subset["rows"], rows):
                keep = np.zeros(start.shape[0], dtype=bool)
                keep[rows] = True
                subset.update(rows=rows.copy(), contacts=contacts.of_rows(keep))
            pose = start[rows].copy()
            pose[:, free] = q
            state = contact_state(subset["contacts"], flanks, pose, self.exponent, self.nodes)
            residual, jacobian = balance(subset["contacts"], state, pose, free, yoke.preload_N,
                                         yoke.spring_rate_N_per_mm)
            return residual, jacobian, self._potential(state, pose)

        return evaluate

    def _solved(self, flanks: PinionFlanks, contacts, start, analytical_start, usable, drive: str,
                evaluate) -> _Solved:
        """Newton from ``start`` with ``evaluate``; the state at the solution by the numpy path."""
        free = FREE[drive]
        solved = newton(evaluate, start[:, free], self._residual_scale(flanks, free), _STEP_CAP[list(free)],
                        self.tolerance, self.max_iterations)
        pose = start.copy()
        pose[:, free] = solved.solution
        state = contact_state(contacts, flanks, pose, self.exponent, self.nodes)
        driven = _driven(drive)
        load = np.bincount(state.row, state.force_N * state.gradient[driven], pose.shape[0])
        if driven == THETA:
            load = load / flanks.pitch_radius_mm
        energy = self._potential(state, pose)
        return _Solved(pose, flank_forces(contacts, state, pose.shape[0], flanks.teeth), load, energy,
                       solved.residual, solved.iterations, solved.converged & usable, analytical_start)

    def _potential(self, state, pose: np.ndarray) -> np.ndarray:
        """U at poses (n, 4), N·mm: ∫ K δ^a dδ = f δ / (a + 1) per node, and the spring's
        preload·w + rate·w²/2."""
        yoke = self.product.yoke
        contacts = np.bincount(state.row, state.force_N * np.maximum(state.penetration_mm, 0.0), pose.shape[0])
        return (contacts / (self.exponent + 1.0) + yoke.preload_N * pose[:, W]
                + 0.5 * yoke.spring_rate_N_per_mm * pose[:, W] ** 2)

    def _result(self, pose, tooth, drive_load, energy, residual, iterations, converged, reference_mm,
                direction, flanks: PinionFlanks) -> MultibodyResult:
        product = self.product
        yoke_force = product.yoke.preload_N + product.yoke.spring_rate_N_per_mm * pose[:, W]
        normal = tooth.sum(axis=(1, 2))
        mu = flank_friction_mu(product) if self.mesh_mu_flank is None else self.mesh_mu_flank
        force, torque = drive_force_N(product, direction, yoke_force, normal, drive_load, mu)
        roll_deg = BENCH_ROLL_PER_BODY_ROLL * np.degrees(pose[:, ROLL])
        prediction = Prediction(pose[:, W] * _UM_PER_MM, roll_deg, force, torque)
        lead_um = (flanks.pitch_radius_mm * pose[:, THETA] - (pose[:, S] - reference_mm)) * _UM_PER_MM
        return MultibodyResult(prediction, pose[:, S], np.degrees(pose[:, THETA]), lead_um, tooth, normal,
                               yoke_force, drive_load, energy, residual, iterations, converged)


def start_poses(model: MultibodyModel, planes: FlankPlanes, flanks: PinionFlanks, rack: RackGeometry,
                s_nominal: np.ndarray, reference: int, drive: str) -> np.ndarray:
    """Newton's starting poses (n, 4) = (w, φ, θ, s) at nominal rack positions s (mm).

    w: the analytical model's yoke travel (seed eq. 16, rigid) less the mesh's
    own compression under the preload (both sides, each a flank of stiffness
    K_flank along the whole face: F = 2 K_flank sin²α w); no roll; θ and s where the
    accumulated pitch has moved the space under the pinion (the rack drive
    turns the pinion back to meet it, the pinion drive slides the rack on).
    """
    product = model.product
    y = planes.position_mm
    cdv_um = along_stroke(y, per_space_values(product, rack).cdv_total_um, s_nominal)
    sin_a = math.sin(math.radians(product.rack.normal_pressure_angle_deg))
    squeeze = product.yoke.preload_N / (2.0 * model.flank_stiffness_N_per_mm * sin_a ** 2)
    shift = np.nan_to_num(np.interp(s_nominal, y, planes.centre_mm - y))
    start = np.zeros((s_nominal.size, 4))
    start[:, W] = np.nan_to_num(cdv_um) / _UM_PER_MM - 1.2 * squeeze
    start[:, THETA] = (s_nominal - y[reference]) / flanks.pitch_radius_mm
    start[:, S] = s_nominal
    if drive == "rack_drive":
        start[:, THETA] -= shift / flanks.pitch_radius_mm
    else:
        start[:, S] += shift
    return start


def _driven(drive: str) -> int:
    """The coordinate the test drives (s in the rack drive, θ in the pinion drive): its ∂U is the
    load the drive must give."""
    return S if drive == "rack_drive" else THETA


def _reach_is_measured(planes: FlankPlanes, flanks: PinionFlanks, s: np.ndarray) -> np.ndarray:
    """Whether every space the rack has within the pinion's reach of positions s has its CMM values."""
    n = planes.position_mm.size
    reach = spaces_in_reach(flanks)
    space = np.searchsorted(planes.position_mm, s, side="right")[:, None] + np.arange(-reach, reach)
    present = (space >= 0) & (space < n)
    return np.all(~present | planes.valid[np.clip(space, 0, n - 1)], axis=1)
