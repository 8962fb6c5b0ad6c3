"""The probe of explore: palpations on the estimated surface, with time and path bookkeeping."""

from __future__ import annotations

import math

import numpy as np

from palpate.plants.tissue import Tissue

from .records import PalpationRecord


class _Odometer:
    """Simulated time and the robot's path over every simulation and transit."""

    def __init__(self):
        self.time = 0.0
        self.length = 0.0
        self.last = None
        self.by_stage: dict = {}

    def add(self, stage: str, positions: np.ndarray, duration: float) -> None:
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        length = float(np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=1))) if len(pos) > 1 else 0.0
        if self.last is not None and len(pos):
            length += float(np.linalg.norm(pos[0] - self.last))
        if len(pos):
            self.last = pos[-1].copy()
        self.time += float(duration)
        self.length += length
        t, l_ = self.by_stage.get(stage, (0.0, 0.0))
        self.by_stage[stage] = (t + float(duration), l_ + length)


class _Probe:
    """``probe(point, normal)`` palpates with one compiled Palpator and records everything."""

    def __init__(self, tissue: Tissue, odometer: _Odometer, seed: int):
        from ..palpation import Palpator

        self.palpator = Palpator(tissue, seed=seed)
        self.odometer = odometer
        self.records: list[PalpationRecord] = []
        self.stage = "coarse"
        self.cache: dict = {}

    def set_timing(self, **values) -> None:
        self.palpator.set_timing(**values)

    def palpate(self, point, normal):
        r = self.palpator.palpate(point, normal, log=["rig.world.y"])
        world = r.log["rig.world.y"]
        r.log = None
        self.odometer.add(self.stage, world, r.duration)
        contact = (r.point - r.contact_depth * r.normal) if math.isfinite(r.contact_depth) else np.full(3, np.nan)
        std = float(r.K_std_local[2, 2]) if np.all(np.isfinite(r.K_std_local)) else math.nan
        usable = not r.failed or r.status == "no convergence"
        self.records.append(PalpationRecord(self.stage, np.array(r.point), np.array(r.normal), np.array(r.K),
                                            float(r.V) if usable else math.nan, float(r.K_nn) if usable else math.nan,
                                            r.status, bool(r.failed), float(r.duration), contact,
                                            np.array(r.preload), std))
        return r

    def __call__(self, point, normal):
        key = (round(float(point[0]) / 1e-9), round(float(point[1]) / 1e-9))
        if key in self.cache:
            return self.cache.pop(key)
        return self.palpate(point, normal)


