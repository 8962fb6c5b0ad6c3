"""Following a stiffness boundary: Algorithm 2's predictor-corrector on palpations, with the stiffness
contrast in place of the force (package docstring)."""

from __future__ import annotations

import math

import numpy as np

from ..kernel import KernelSearchResult, stiffness_volume
from .probe import _Probe
from .rules import TURNS, _edge_distance, _inside
from .surface import SurfaceEstimate


def _crossing(a, b, Va, Vb, t):
    """Where V = t on the segment a-b, linear in V (clipped to the segment)."""
    if not (math.isfinite(Va) and math.isfinite(Vb)) or Va == Vb:
        return 0.5 * (np.asarray(a) + np.asarray(b))
    s = float(np.clip((t - Va) / (Vb - Va), 0.0, 1.0))
    return np.asarray(a) + s * (np.asarray(b) - np.asarray(a))


def _boundary_start(ks: KernelSearchResult, t: float, area, margin: float):
    """(start (2,), heading (2,), m (2, towards hard)) from the finest exceeding pairs across t, or None.

    The start is the crossing nearest the area's edge among those at least ``margin`` inside it
    (the deepest one if none is).
    """
    pairs = [(a, b, lev) for a, b, lev in ks.pairs
             if np.isfinite(ks.criterion[a]) and np.isfinite(ks.criterion[b])
             and (ks.criterion[a] > t) != (ks.criterion[b] > t)]
    if not pairs:
        return None
    finest = max(lev for _, _, lev in pairs)
    pairs = [p for p in pairs if p[2] == finest]
    cross = np.array([_crossing(ks.positions[a], ks.positions[b], ks.criterion[a], ks.criterion[b], t)
                      for a, b, _ in pairs])
    depth = np.array([_edge_distance(c, area) for c in cross])
    inner = depth >= margin
    k = int(np.argmin(np.where(inner, depth, np.inf))) if inner.any() else int(np.argmax(depth))
    start = cross[k]
    a, b, _ = pairs[k]
    hard, soft = (b, a) if ks.criterion[b] > t else (a, b)
    across = ks.positions[hard] - ks.positions[soft]
    across = across / np.linalg.norm(across)
    near = cross[np.linalg.norm(cross - start, axis=1) <= 1.5 * ks.step_max]
    if near.shape[0] >= 2:
        c = near - near.mean(axis=0)
        heading = np.linalg.svd(c, full_matrices=False)[2][0]
    else:
        heading = np.array([-across[1], across[0]])
    centre = np.array([0.5 * (area[0] + area[1]), 0.5 * (area[2] + area[3])])
    if heading @ (centre - start) < 0:
        heading = -heading
    m = np.array([-heading[1], heading[0]])
    if m @ across < 0:
        m = -m
    return start, heading / np.linalg.norm(heading), m


class _Side:
    """V at a point of the plane, palpated on the estimated surface; which side of t it is on."""

    def __init__(self, probe: _Probe, surface: SurfaceEstimate, t: float):
        self.probe, self.surface, self.t = probe, surface, t

    def __call__(self, xy):
        z = float(self.surface.height(xy[0], xy[1]))
        n = np.asarray(self.surface.normal(xy[0], xy[1])).reshape(3)
        r = self.probe(np.array([xy[0], xy[1], z]), n)
        usable = not r.failed or r.status == "no convergence"
        V = stiffness_volume(r.K) if usable else math.nan
        return V


def _correct(side: _Side, p, m, mu_c, tol, area, max_out=4):
    """Corrector: bracket the crossing from p across m (towards the other side) and bisect (package docstring).

    Returns (node (2,), (hard end, soft end), palpations, reason or None).
    """
    t = side.t
    q0 = np.asarray(p, dtype=np.float64)
    V0 = side(q0)
    if not math.isfinite(V0):
        return None, None, "palpation_failed"
    s0 = V0 > t
    p0, Vp = q0.copy(), V0
    q1, V1, why = None, None, "feature_lost"
    for direction in ((-m if s0 else m), (m if s0 else -m)):
        q0, V0 = p0, Vp
        for _ in range(max_out):
            q = q0 + mu_c * direction
            if not _inside(q, area, tol=2 * mu_c):
                why = "left_area"
                break
            Vq = side(q)
            if not math.isfinite(Vq):
                why = "palpation_failed"
                break
            if (Vq > t) != s0:
                q1, V1 = q, Vq
                break
            q0, V0 = q, Vq
        if q1 is not None:
            break
    if q1 is None:
        return None, None, why
    while np.linalg.norm(q1 - q0) > tol * (1 + 1e-9):
        qm = 0.5 * (q0 + q1)
        Vm = side(qm)
        if not math.isfinite(Vm):
            break
        if (Vm > t) == s0:
            q0, V0 = qm, Vm
        else:
            q1, V1 = qm, Vm
    node = _crossing(q0, q1, V0, V1, t)
    hard, soft = (q0, q1) if s0 else (q1, q0)
    return node, (hard, soft), None


def follow_boundary(side: _Side, start, heading, m, mu_p: float, tol: float, area, max_length: float):
    """Follow the stiffness boundary from ``start`` (package docstring): (path (n, 2), brackets, reason)."""
    mu_c = 0.5 * mu_p
    node, bracket, reason = _correct(side, start, m, mu_c, tol, area)
    if node is None:
        return np.zeros((0, 2)), [], "no_boundary_at_start" if reason == "feature_lost" else reason
    first = node.copy()
    m0 = m.copy()

    def walk(node, h, m, bracket):
        path, brackets = [node], [bracket]
        travelled, reason = 0.0, "max_length"
        while travelled < max_length:
            new, why = None, "left_area"
            for turn in TURNS:
                c, s_ = math.cos(turn), math.sin(turn)
                # turn towards the hard side first (m is h turned +90 deg or -90 deg)
                sign = 1.0 if (m @ np.array([-h[1], h[0]])) > 0 else -1.0
                ht = np.array([c * h[0] - sign * s_ * h[1], sign * s_ * h[0] + c * h[1]])
                p = node + mu_p * ht
                if not _inside(p, area):
                    why = "left_area"
                    if turn == 0.0:
                        break
                    continue
                mt = np.array([-ht[1], ht[0]])
                if mt @ m < 0:
                    mt = -mt
                new, br, why = _correct(side, p, mt, mu_c, tol, area)
                if new is not None or why != "feature_lost":
                    break
            if new is None:
                reason = why
                break
            step = new - node
            if np.linalg.norm(step) < 1e-9:
                reason = "stalled"
                break
            travelled += float(np.linalg.norm(step))
            h = step / np.linalg.norm(step)
            m = np.array([-h[1], h[0]])
            if m @ (br[0] - br[1]) < 0:
                m = -m
            node = new
            path.append(node)
            brackets.append(br)
            if len(path) >= 4 and np.linalg.norm(node - first) < mu_p:
                path.append(first.copy())
                reason = "closed"
                break
        return path, brackets, reason

    path, brackets, reason = walk(node, np.asarray(heading, dtype=np.float64), m0, bracket)
    if reason != "closed" and _edge_distance(first, area) > mu_p:
        back, back_brackets, back_reason = walk(first, -np.asarray(heading, dtype=np.float64), m0, bracket)
        path = back[::-1] + path[1:]
        brackets = back_brackets[::-1] + brackets[1:]
        reason = f"{back_reason} / {reason}"
    return np.array(path), brackets, reason


