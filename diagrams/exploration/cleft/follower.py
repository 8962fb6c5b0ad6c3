"""The compiled cleft follower: one diagram runs the whole of Algorithm 2 under one
:class:`~palpate.blocks.supervisory.StateMachine` (package docstring)."""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, replace

import numpy as np

from palpate.blocks import Constant, Sum
from palpate.blocks.paper.cleft_following import CleftMonitor, ForceCorrector, LeastConstraint, TargetRamp
from palpate.blocks.checks import positive
from palpate.blocks.supervisory import Machine, StateMachine, concat
from palpate.diagrams.diagram import Diagram
from palpate.plants.tissue import Tissue

from ..palpation import local_frame
from ..rig import BASE_PERIOD, CONTROL_PERIOD, rig_diagram
from .result import CleftResult, _result_from_rows
from .settings import MODES, CleftSettings, _check_run_inputs


def cleft_machine(settings: CleftSettings = CleftSettings()) -> Machine:
    """The sequence of the module docstring as a :class:`~palpate.blocks.supervisory.Machine` (robot-relative coordinates).

    Inputs: ``f`` (3, filtered force, N), ``pf`` (3, filtered position, m), ``ramp``
    (3, the commanded position, m), ``arrived`` (1), ``pred_step``, ``pred_dir`` (3), ``valid`` (1), ``corr_step``,
    ``corr_dir`` (3), ``corr_mag``, ``corr_len`` (1), ``converged``, ``done`` (1).
    Outputs: ``target`` (3), ``speed`` (1), ``exc_p``, ``exc_v``, ``exc_a`` (3),
    ``est_p``, ``est_f`` (3), ``reset`` (1), ``heading``, ``cdir`` (3), ``clen`` (1),
    ``node`` (3), ``n_nodes``, ``n_corr``, ``palpating`` (1). Parameters: ``start``
    (3, the insertion point relative to the robot's zero), ``heading`` (3), ``mu_c``,
    ``eps_f``, ``max_corr``, ``retries``, ``insert_speed``, ``move_speed``, ``relax``, ``settle``,
    ``check``, ``excite_min``, ``excite_max``, ``amplitude``, ``force_limit``, ``release_max``,
    ``release_speed``.
    """
    s = settings
    ps = s.palpation
    n = s.normal if s.normal is not None else np.array([0.0, 0.0, 1.0])
    R = local_frame(n)
    params = dict(start=np.zeros(3), heading=np.array([1.0, 0.0, 0.0]), mu_c=s.mu_c, eps_f=s.eps_f,
                  max_corr=float(s.max_corrector_steps), retries=float(s.palpation_retries),
                  insert_speed=ps.approach_speed, move_speed=s.move_speed,
                  relax=s.relax, settle=ps.settle, check=s.check, excite_min=ps.excite_min,
                  excite_max=ps.excite_max, amplitude=s.amplitude, force_limit=ps.force_limit,
                  release_max=s.release_max, release_speed=s.release_speed)
    m = Machine(
        modes=MODES, initial="insert",
        inputs={"f": 3, "pf": 3, "ramp": 3, "arrived": 1, "pred_step": 3, "pred_dir": 3, "valid": 1, "corr_step": 3,
                "corr_dir": 3, "corr_mag": 1, "corr_len": 1, "converged": 1, "done": 1},
        outputs={"target": 3, "speed": 1, "exc_p": 3, "exc_v": 3, "exc_a": 3, "est_p": 3, "est_f": 3, "reset": 1,
                 "heading": 3, "cdir": 3, "clen": 1, "node": 3, "n_nodes": 1, "n_corr": 1, "palpating": 1},
        registers={"target": 3, "node": 3, "heading": 3, "cdir": 3, "clen": 1, "n_corr": 1, "n_nodes": 1,
                   "n_retry": 1, "p0": 3, "f0": 3},
        params=params, frequencies=tuple(float(v) for v in s.frequencies),
        terminal=("lost", "finished", "force_limit"),
    )
    P, inp, reg = m.param, m.input, m.register
    f, pf = inp("f"), inp("pf")
    dwell = m.dwell
    zero3 = m.const(np.zeros(3))
    A = 0.5 * P("amplitude")
    sines = R @ (concat(*[m.sin(i) for i in range(3)]) * A)
    vel = R @ (concat(*[m.omega(i) * m.cos(i) for i in range(3)]) * A)
    acc = R @ (concat(*[(-1.0 * m.omega(i) * m.omega(i)) * m.sin(i) for i in range(3)]) * A)
    arrived = (inp("arrived") > 0.5) & (dwell >= 2.0 * m.period)

    m.transition("*", "force_limit", when=f.norm() > P("force_limit"), name="force limit")
    m.transition("insert", "relax", when=arrived & (dwell >= 0.01), latch={"target": P("start"),
                                                                          "heading": P("heading")},
                 name="inserted")
    m.transition("relax", "release", when=dwell >= P("relax"), name="relaxed")
    unloaded = (f.dot(m.const(n)) <= 0.0) | (dwell * P("release_speed") >= P("release_max"))
    m.transition("release", "settle", when=unloaded,
                 latch={"target": inp("ramp"), "node": inp("ramp"), "n_nodes": reg("n_nodes") + 1.0, "n_corr": 0.0},
                 name="node 0")
    m.transition("settle", "palpate", when=dwell >= P("settle"), latch={"p0": pf, "f0": f}, name="settled")
    ended = ((dwell >= P("excite_min")) & (inp("converged") > 0.5)) | (dwell >= P("excite_max"))
    valid = inp("valid") > 0.5
    m.transition("palpate", "settle", when=ended & ~valid & (reg("n_retry") < P("retries") - 0.5),
                 latch={"n_retry": reg("n_retry") + 1.0}, name="palpate again")
    m.transition("palpate", "lost", when=ended & ~valid, name="cleft test failed")
    m.transition("palpate", "finished", when=ended & valid & (inp("done") > 0.5), name="done")
    m.transition("palpate", "predict", when=ended & valid,
                 latch={"target": reg("node") + inp("pred_step"), "heading": inp("pred_dir"), "n_corr": 0.0,
                        "clen": P("mu_c"), "cdir": zero3, "n_retry": 0.0}, name="predictor step")
    m.transition(("predict", "correct"), "check", when=arrived, name="arrived")
    accept = (dwell >= P("check")) & ((inp("corr_mag") <= P("eps_f")) | (reg("n_corr") >= P("max_corr") - 0.5))
    m.transition("check", "settle", when=accept,
                 latch={"node": reg("target"), "n_nodes": reg("n_nodes") + 1.0}, name="node accepted")
    m.transition("check", "correct", when=dwell >= P("check"),
                 latch={"target": reg("target") + inp("corr_step"), "cdir": inp("corr_dir"),
                        "clen": inp("corr_len"), "n_corr": reg("n_corr") + 1.0}, name="corrector step")

    m.output("*", target=reg("target"), speed=P("move_speed"), exc_p=zero3, exc_v=zero3, exc_a=zero3,
             est_p=zero3, est_f=zero3, reset=1.0, heading=reg("heading"), cdir=reg("cdir"), clen=reg("clen"),
             node=reg("node"), n_nodes=reg("n_nodes"), n_corr=reg("n_corr"), palpating=0.0)
    m.output("insert", target=P("start"), speed=P("insert_speed"))
    m.output("release", target=P("start") + m.const(n) * P("release_max"), speed=P("release_speed"))
    m.output("palpate", exc_p=sines, exc_v=vel, exc_a=acc, est_p=pf - reg("p0"), est_f=zero3 - f, reset=0.0,
             palpating=1.0)
    return m


def cleft_controller(settings: CleftSettings = CleftSettings()) -> Diagram:
    """The follower's controller (module docstring) as a nested diagram at 1 kHz, for the rig.

    Exported inputs ``p`` (m), ``v`` (m/s) of the robot, ``f_sensed`` (the filtered force, N) and
    ``p_filtered`` (m); output ``f``, the actuator force (N). Blocks: ``sm``, ``ramp``, ``p_d``,
    ``v_d``, ``ct``, ``f_extra``, ``est``, ``pred``, ``corr``, ``monitor``. The computed torque's
    model and the estimator's noise are the rig's of ``settings.palpation``.
    """
    if not isinstance(settings, CleftSettings):
        raise ValueError(f"settings: expected a CleftSettings, got {type(settings).__name__}")
    s, ps = settings, settings.palpation
    rig = ps.rig()
    n = s.normal
    Tc = CONTROL_PERIOD
    d = Diagram(dt=None, name="cleft_controller")
    d.add("sm", StateMachine(cleft_machine(s), sample_time=Tc))
    d.add("ramp", TargetRamp(np.zeros(3), sample_time=Tc))
    d.add("p_d", Sum("++", width=3, sample_time=Tc))
    d.add("v_d", Sum("++", width=3, sample_time=Tc))
    d.add("ct", rig.computed_torque(ps.bandwidth, sample_time=Tc))
    d.add("f_extra", Constant(np.zeros(3)))
    d.add("est", ps.estimator())
    d.add("pred", LeastConstraint(n, s.anisotropy_max, s.wall_ratio_min, sample_time=Tc))
    d.add("corr", ForceCorrector(n, s.shrink, sample_time=Tc))
    d.add("monitor", CleftMonitor(s.mu_p, 1.0, max_nodes=s.max_nodes, window=s.window,
                                  progress_fraction=s.progress_fraction, boost=s.boost, boost_max=s.boost_max,
                                  remedy=s.remedy, sample_time=Tc))
    d.export_input("p", "ct.p", width=3)
    d.export_input("v", "ct.v", width=3)
    d.export_input("f_sensed", "sm.f", "corr.f", width=3)
    d.export_input("p_filtered", "sm.pf", width=3)
    d.connect("sm.target", "ramp.target")
    d.connect("ramp.p", "sm.ramp")
    d.connect("sm.speed", "ramp.speed")
    d.connect("ramp.p", "p_d.u1")
    d.connect("sm.exc_p", "p_d.u2")
    d.connect("ramp.v", "v_d.u1")
    d.connect("sm.exc_v", "v_d.u2")
    d.connect("p_d.y", "ct.p_d")
    d.connect("v_d.y", "ct.v_d")
    d.connect("sm.exc_a", "ct.a_d")
    d.connect("f_extra.y", "ct.f_extra")
    d.connect("ramp.arrived", "sm.arrived")
    d.connect("sm.est_p", "est.p")
    d.connect("sm.est_f", "est.f")
    d.connect("sm.reset", "est.reset")
    d.connect("est.converged", "sm.converged")
    d.connect("est.K", "pred.K", "monitor.K")
    d.connect("sm.heading", "pred.previous")
    d.connect("monitor.step_length", "pred.length")
    d.connect("pred.step", "sm.pred_step", "monitor.step")
    d.connect("pred.direction", "sm.pred_dir", "monitor.direction")
    d.connect("pred.valid", "sm.valid", "monitor.valid")
    d.connect("pred.singular_values", "monitor.singular_values")
    d.connect("sm.cdir", "corr.previous")
    d.connect("sm.clen", "corr.length")
    d.connect("corr.step", "sm.corr_step")
    d.connect("corr.direction", "sm.corr_dir")
    d.connect("corr.magnitude", "sm.corr_mag", "monitor.force")
    d.connect("corr.length_next", "sm.corr_len")
    d.connect("monitor.done", "sm.done")
    d.connect("sm.node", "monitor.node")
    d.connect("sm.n_nodes", "monitor.n_nodes")
    d.connect("sm.n_corr", "monitor.corrections")
    d.connect("sm.palpating", "monitor.palpating")
    d.export_output("f", "ct.f")
    return d


def cleft_diagram(tissue: Tissue, settings: CleftSettings = CleftSettings(), seed: int = 0) -> Diagram:
    """The follower's diagram of the module docstring on ``Diagram(dt=2e-4)`` (a copy of ``tissue`` inside).

    One block, ``rig``: :func:`~palpate.diagrams.exploration.rig.rig_diagram` with the robot and
    sensor of ``settings.palpation`` (its :meth:`~PalpationSettings.rig`) around
    :func:`cleft_controller` (inner names ``rig.ctrl.sm``, ``rig.ctrl.monitor``, ...). seed: the
    sensor's noise seed.
    """
    if not isinstance(tissue, Tissue):
        raise ValueError(f"tissue: expected a plants.Tissue, got {type(tissue).__name__}")
    d = Diagram(dt=BASE_PERIOD, name="cleft_follower")
    d.add("rig", rig_diagram(copy.deepcopy(tissue), cleft_controller(settings), settings.palpation.rig(), seed=seed))
    return d


class CleftFollower:
    """Follows clefts of one tissue with one compiled diagram (see the module docstring).

    ``follower.run(start, heading, distance, seed=...)`` explores from ``start``
    (m, world, the insertion point inside the cleft at the working depth) with
    the initial ``heading`` (the sign rule's first reference) for a path length
    of ``distance`` (m). Compiled once here; every run only sets parameters and
    resets (the start, the heading, the distance, the sensor seed, and the
    settings listed in :meth:`set`).

    Args:
        tissue: a ``palpate.plants.Tissue`` (copied into the diagram); its clefts are the
            ground truth of ``CleftResult.error``.
        settings: :class:`CleftSettings`.
        specialize: compile the loop for this layout (see ``Diagram.compile``).
    """

    TUNABLE = ("mu_p", "mu_c", "eps_f", "max_corrector_steps", "shrink", "anisotropy_max", "wall_ratio_min",
               "palpation_retries",
               "progress_fraction", "boost", "boost_max", "remedy", "move_speed", "check", "relax", "amplitude",
               "release_max", "release_speed")

    def __init__(self, tissue: Tissue, settings: CleftSettings | None = None, specialize: bool = False):
        self.settings = settings if settings is not None else CleftSettings()
        if not isinstance(self.settings, CleftSettings):
            raise ValueError(f"settings: expected a CleftSettings, got {type(self.settings).__name__}")
        self.tissue = tissue
        self.diagram = cleft_diagram(tissue, self.settings)
        started = time.perf_counter()
        self.sim = self.diagram.compile(log=[], progress=False, specialize=specialize)
        self.compile_time = time.perf_counter() - started
        ctrl = self.diagram.blocks["rig"].blocks["ctrl"]
        self.sm = ctrl.blocks["sm"]
        self.monitor = ctrl.blocks["monitor"]

    def set(self, **values) -> None:
        """Change settings (names in ``TUNABLE``) for later runs without recompiling."""
        unknown = set(values) - set(self.TUNABLE)
        if unknown:
            raise ValueError(f"set: {sorted(unknown)} cannot change without a new compile; tunable: {self.TUNABLE}")
        new = replace(self.settings, **values)  # validates
        sim = self.sim
        sim.set_param("rig.ctrl.sm.mu_c", new.mu_c)
        sim.set_param("rig.ctrl.sm.eps_f", new.eps_f)
        sim.set_param("rig.ctrl.sm.max_corr", float(new.max_corrector_steps))
        sim.set_param("rig.ctrl.sm.retries", float(new.palpation_retries))
        sim.set_param("rig.ctrl.sm.move_speed", new.move_speed)
        sim.set_param("rig.ctrl.sm.check", new.check)
        sim.set_param("rig.ctrl.sm.relax", new.relax)
        sim.set_param("rig.ctrl.sm.release_max", new.release_max)
        sim.set_param("rig.ctrl.sm.release_speed", new.release_speed)
        sim.set_param("rig.ctrl.sm.amplitude", new.amplitude)
        sim.set_param("rig.ctrl.corr.shrink", new.shrink)
        sim.set_param("rig.ctrl.pred.anisotropy_max", new.anisotropy_max)
        sim.set_param("rig.ctrl.pred.wall_ratio_min", new.wall_ratio_min)
        sim.set_param("rig.ctrl.monitor.mu_p", new.mu_p)
        sim.set_param("rig.ctrl.monitor.progress_fraction", new.progress_fraction)
        sim.set_param("rig.ctrl.monitor.boost", new.boost)
        sim.set_param("rig.ctrl.monitor.boost_max", new.boost_max)
        sim.set_param("rig.ctrl.monitor.remedy", 1.0 if new.remedy else 0.0)
        self.settings = new

    def max_duration(self, distance: float) -> float:
        """A time limit (s) for a path of ``distance``: 4x the nodes at mu_p, each at its longest, plus insertion."""
        s, ps = self.settings, self.settings.palpation
        nodes = min(s.max_nodes, 4 * int(math.ceil(distance / s.mu_p)) + 4)
        per_node = ((1 + s.palpation_retries) * (ps.settle + ps.excite_max) + s.boost_max * s.mu_p / s.move_speed
                    + 2 * s.check
                    + s.max_corrector_steps * (s.check + s.mu_c / s.move_speed + 0.01))
        insert = s.lift / ps.approach_speed + s.relax + s.release_max / s.release_speed + 0.1
        return insert + nodes * per_node

    def run(self, start, heading, distance, seed: int = 0, log=None, log_every: int = 5,
            max_duration: float | None = None, score: bool = True) -> CleftResult:
        """Explore from ``start`` along ``heading`` for ``distance`` m; returns a :class:`CleftResult`.

        seed: the force sensor's noise seed. log: signals to record (e.g. ``["rig.p_world",
        "rig.ctrl.sm.mode", "rig.f_sensed"]``), every ``log_every`` ticks. max_duration:
        simulated time limit, s (default :meth:`max_duration`); reaching it gives
        the reason "timeout". score: compute ``CleftResult.error`` from the tissue's clefts
        (ground truth, default True); False leaves it None, so that a run reads nothing
        of the true cleft (an exploration scores it separately).
        """
        s = self.settings
        start, h, distance = _check_run_inputs(start, heading, distance, s)
        self.tissue.check_inside(start[0], start[1], "start")
        n = s.normal if s.normal is not None else np.array([0.0, 0.0, 1.0])
        origin = start + s.lift * n
        sim = self.sim
        sim.set_param("rig.origin.value", origin)
        sim.set_param("rig.ctrl.sm.start", start - origin)
        sim.set_param("rig.ctrl.sm.heading", h)
        sim.set_param("rig.ctrl.monitor.distance", distance)
        sim.set_param("rig.chain.sensor.seed", float(seed))
        sim.reset()
        limit = self.max_duration(distance) if max_duration is None else positive("max_duration (s)", max_duration)
        started = time.perf_counter()
        res = sim.run(duration=limit, log=log if log is not None else [], log_every=log_every, progress=False)
        wall = time.perf_counter() - started
        state = sim.get_state("rig.ctrl.sm")
        mode = self.sm.modes[int(round(float(state["mode"])))]
        entry = state["entry_times"]
        phases = {m_: float(entry[i]) for i, m_ in enumerate(self.sm.modes) if entry[i] >= 0}
        rec = self.monitor.records(sim.get_state("rig.ctrl.monitor"))
        nodes = rec["node"].shape[0]
        if sim.stopped_by != "rig.ctrl.sm":
            reason = "timeout"
        elif mode == "lost":
            reason = "no_cleft_at_start" if nodes <= 1 else "feature_lost"
        elif mode == "force_limit":
            reason = "force_limit"
        elif nodes >= s.max_nodes:
            reason = "max_nodes"
        else:
            reason = "distance"
        palpated = rec["palpated"][:, 0] > 0.5
        predicted = np.where(palpated[:, None] & (rec["valid"] > 0.5), rec["node"] + rec["step"], np.nan) + origin
        if nodes:
            predicted[-1] = np.nan  # the last node's step was never taken
        rows = []
        for i in range(nodes):
            rows.append(dict(
                node=rec["node"][i] + origin, predicted=predicted[i],
                K=rec["K"][i].reshape(3, 3) if palpated[i] else np.full((3, 3), np.nan),
                sv=rec["singular_values"][i], direction=rec["direction"][i],
                step_length=float(np.linalg.norm(rec["step"][i])) if palpated[i] else math.nan,
                corrections=float(rec["corrections"][i, 0]), force=float(rec["force"][i, 0]),
                cycling=float(rec["cycling"][i, 0]), valid=float(rec["valid"][i, 0]) if palpated[i] else 0.0))
        travelled = float(rec["travelled"][-1, 0]) if nodes else 0.0
        duration = float(sim.k * sim.dt)
        clefts = list(self.tissue.clefts) if score else []
        result = _result_from_rows(rows, travelled, reason, clefts, s, wall, duration,
                                   log=res if log is not None else None, phases=phases)
        if nodes:
            result.off_map = not bool(np.all(self.tissue.contains(result.path[:, 0], result.path[:, 1])))
        return result


def follow_cleft(tissue: Tissue, start, heading, distance, mu_p: float | None = None, mu_c: float | None = None,
                 eps_f: float | None = None, *, settings: CleftSettings | None = None,
                 seed: int = 0, log=None, score: bool = True,
                 **overrides) -> CleftResult:
    """Follow a cleft of ``tissue`` from ``start`` (m) along ``heading`` for ``distance`` (m): Algorithm 2.

    One compiled diagram runs the whole loop (see the module docstring);
    ``mu_p`` (m), ``mu_c`` (m), ``eps_f`` (N) and any other :class:`CleftSettings`
    field given as a keyword override ``settings``. For many runs on one tissue,
    keep a :class:`CleftFollower`. ``score=False`` leaves ``CleftResult.error`` None (no
    ground-truth query; see :meth:`CleftFollower.run`). Returns a :class:`CleftResult`.
    """
    s = settings if settings is not None else CleftSettings()
    if not isinstance(s, CleftSettings):
        raise ValueError(f"settings: expected a CleftSettings, got {type(s).__name__}")
    for name, value in (("mu_p", mu_p), ("mu_c", mu_c), ("eps_f", eps_f)):
        if value is not None:
            overrides[name] = value
    unknown = set(overrides) - {f for f in asdict(s)}
    if unknown:
        raise ValueError(f"unknown settings {sorted(unknown)}; CleftSettings fields: {list(asdict(s))}")
    s = replace(s, **overrides)
    start_checked = _check_run_inputs(start, heading, distance, s)[0]
    if isinstance(tissue, Tissue):
        tissue.check_inside(start_checked[0], start_checked[1], "start")  # before the compile
    return CleftFollower(tissue, s).run(start, heading, distance, seed=seed, log=log, score=score)
