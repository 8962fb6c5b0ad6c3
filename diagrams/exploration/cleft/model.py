"""Algorithm 2 on a quasi-static geometric model of a cleft: the compiled follower's rules (the same numba
kernels) on the ground-truth walls of ``palpate.plants.cleft``, milliseconds per path."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from palpate.blocks.checks import non_negative, positive
from palpate.blocks.paper.cleft_following import corrector_step, least_constraint, monitor_node
from palpate.plants.cleft import Cleft
from palpate.plants.contact import MINDLIN_SHEAR_RATIO, probe_reach_array

from .result import CleftResult, _result_from_rows
from .settings import MM, CleftSettings, _check_run_inputs


class _Walls:
    """The quasi-static walls of a slot (``palpate.plants.cleft``): penetration forces and stick-slip shear.

    In the horizontal plane: a wall in contact at penetration delta pushes with
    ``k_wall delta`` along its push direction; along the cleft it holds the probe
    with its shear stiffness ``k_t = shear_ratio k_wall`` from where it stuck,
    up to ``mu k_wall delta``, and slides beyond (the shear displacement u is
    advanced by each move's component along the tangent and clamped to
    ``mu k_wall delta / k_t``). No damping, relaxation or mass: the model is
    quasi-static.
    """

    def __init__(self, cleft: Cleft, reach: float, mu: float, shear_ratio: float):
        self.cleft, self.reach, self.shear = cleft, float(reach), float(shear_ratio)
        own = cleft.friction is not None
        self.mu_of = (lambda q: float(cleft.friction_at(q[:2]))) if own else (lambda q: float(mu))
        self.u = np.zeros(2)  # shear displacement of the left and right wall along t, m

    def penetrations(self, p):
        left, right = self.cleft.wall_penetrations(p[:2], self.reach)
        return np.array([float(left), float(right)])

    def move(self, p0, p1):
        """Advance the walls' shear from p0 to p1 (a short straight move)."""
        f = self.cleft.frame(p1[:2])
        t = np.r_[f.tangent, 0.0]
        delta = self.penetrations(p1)
        k_w = self.cleft.wall_stiffness
        limit = self.mu_of(p1) * k_w * delta / (self.shear * k_w)
        self.u = np.where(delta > 0, np.clip(self.u + (p1 - p0) @ t, -limit, limit), 0.0)

    def force(self, p):
        """In-plane force (3, N) of the walls on the probe at p."""
        f = self.cleft.frame(p[:2])
        t = np.r_[f.tangent, 0.0]
        m = np.r_[-f.tangent[1], f.tangent[0], 0.0]
        delta = self.penetrations(p)
        k_w = self.cleft.wall_stiffness
        push = -k_w * delta[0] * m + k_w * delta[1] * m
        shear = -self.shear * k_w * np.sum(np.where(delta > 0, self.u, 0.0)) * t
        return push + shear

    def stiffness(self, p):
        """The walls' tensor while they stick (``Cleft.stiffness``)."""
        return self.cleft.stiffness(p[:2], self.reach, self.shear).reshape(3, 3)


def follow_cleft_model(cleft: Cleft, start, heading, distance, settings: CleftSettings | None = None, *,
                       stiffness_noise: float = 0.0, seed: int = 0,
                       friction: float = 0.0, shear_ratio: float = MINDLIN_SHEAR_RATIO,
                       probe_radius: float = 3.25 * MM, depth: float | None = None,
                       normal_force: float = 0.3, substep: float = 0.02 * MM, **overrides) -> CleftResult:
    """Algorithm 2 with the rules of the compiled follower on a quasi-static geometric model.

    The model: the probe's tip is ``depth`` (m; default ``-start[2]``, a top surface at
    z = 0) below the top surface, so its reach into the slot's walls is ``a =
    probe_reach(depth, probe_radius)``. At a probe position p the palpation returns the
    walls' tensor while they stick (``cleft.stiffness(p, a, shear_ratio)``, the tensor
    ``palpate.plants.Tissue`` reports) plus, with ``stiffness_noise`` (N/m), a symmetric
    Gaussian perturbation of that std on every entry; the sensed force is the walls'
    penetration forces and their stick-slip shear along the cleft (:class:`_Walls`;
    friction the cleft's own or ``friction``, updated every ``substep`` of each straight
    move), plus ``normal_force`` along z (projected out by the plane). Moves are exact (no dynamics, no sensor
    noise). The same kernels as the compiled blocks decide: :func:`least_constraint`
    (sign rule and cleft test), :func:`corrector_step`, :func:`monitor_node` (cycling,
    remedy, path length). ``overrides`` replace fields of ``settings``.
    """
    if not isinstance(cleft, Cleft):
        raise ValueError(f"cleft: expected a plants.cleft.Cleft, got {type(cleft).__name__}")
    s = replace(settings or CleftSettings(), **overrides) if overrides else (settings or CleftSettings())
    start, h, distance = _check_run_inputs(start, heading, distance, s)
    non_negative("stiffness_noise (N/m)", stiffness_noise)
    non_negative("normal_force (N)", normal_force)
    positive("substep (m)", substep)
    non_negative("friction", friction)
    positive("shear_ratio", shear_ratio)
    positive("probe_radius (m)", probe_radius)
    depth = -float(start[2]) if depth is None else positive("depth (m)", depth)
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    plane = s.plane_array()
    n = s.normal if s.normal is not None else np.array([0.0, 0.0, 1.0])
    walls = _Walls(cleft, float(probe_reach_array(depth, probe_radius)), friction, shear_ratio)
    d, sv = np.zeros(3), np.zeros(3)
    S, W, V, w = np.zeros(9), np.zeros(9), np.zeros(9), np.zeros(3)
    step, cdir_new = np.zeros(3), np.zeros(3)
    ring = np.zeros(3 * (s.window + 1))
    p = start.copy()

    def force_at(q):
        return walls.force(q) + normal_force * n

    def move(q0, q1):
        n_sub = max(1, int(math.ceil(np.linalg.norm(q1 - q0) / substep)))
        prev = q0
        for i in range(1, n_sub + 1):
            q = q0 + (q1 - q0) * (i / n_sub)
            walls.move(prev, q)
            prev = q
        return q1.copy()

    rows = []
    travelled, mult, hold, n_seen = 0.0, 1.0, 0.0, 0

    def register(q, corrections, fmag, direction):
        nonlocal travelled, mult, hold, n_seen
        travelled, _, cyc, mult, hold = monitor_node(ring, n_seen, s.window, q, direction, travelled, mult, hold,
                                                     s.mu_p, s.progress_fraction, s.boost, s.boost_max,
                                                     1.0 if s.remedy else 0.0)
        n_seen += 1
        rows.append(dict(node=q.copy(), corrections=corrections, force=fmag, cycling=cyc, multiplier=mult,
                         K=np.full((3, 3), np.nan), direction=np.full(3, np.nan), sv=np.full(3, np.nan),
                         valid=0.0, predicted=np.full(3, np.nan), step_length=math.nan))

    f0 = force_at(p)
    register(p, 0, float(np.linalg.norm(f0 - (f0 @ n) * n)), h)
    reason = None
    while reason is None:
        for attempt in range(s.palpation_retries + 1):
            K = walls.stiffness(p).copy()
            if stiffness_noise > 0:
                E = rng.normal(0.0, stiffness_noise, (3, 3))
                K += np.triu(E) + np.triu(E, 1).T
            anis, wall = least_constraint(K.ravel(), plane, h, d, sv, S, W, V, w)
            valid = anis <= s.anisotropy_max and wall >= s.wall_ratio_min
            if valid:
                break
        row = rows[-1]
        length = s.mu_p * mult
        row.update(K=K, direction=d.copy(), sv=sv.copy(), valid=1.0 if valid else 0.0, step_length=length)
        if not valid:
            reason = "no_cleft_at_start" if n_seen == 1 else "feature_lost"
            break
        if travelled >= distance:
            reason = "distance"
            break
        if n_seen >= s.max_nodes:
            reason = "max_nodes"
            break
        target = p + length * d
        row["predicted"] = target.copy()
        p = move(p, target)
        h = d.copy()
        clen, cdir, n_corr = s.mu_c, np.zeros(3), 0
        while True:
            mag, clen_next = corrector_step(force_at(p), plane, cdir, clen, s.shrink, step, cdir_new)
            if mag <= s.eps_f or n_corr >= s.max_corrector_steps:
                break
            p = move(p, p + step)
            cdir, clen = cdir_new.copy(), clen_next
            n_corr += 1
        register(p, n_corr, mag, h)
    return _result_from_rows(rows, travelled, reason, [cleft], s, time.perf_counter() - started, None)


