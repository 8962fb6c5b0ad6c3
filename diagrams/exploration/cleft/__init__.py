"""Following a cleft: the predictor-corrector of the paper's Algorithm 2 (Sec. 4.4, 5.3, Figs. 12, 13).

:class:`CleftFollower` builds and compiles, once per tissue, one diagram that
runs the whole of Algorithm 2 -- insertion, and for every node palpation
(the paper's excitation, the impedance RLS), the SVD of K, the predictor step,
the corrector steps -- under one :class:`~palpate.blocks.supervisory.StateMachine`, with
no Python between the ticks; :func:`follow_cleft` is the one-call form.
:func:`follow_cleft_model` runs the same rules (the same numba kernels) on a
quasi-static geometric model of a cleft (ground-truth K and wall force of
``palpate.plants.cleft``): milliseconds per path, for testing the logic and mapping
the failure boundary.

The diagram (``Diagram(dt=2e-4)``) is one block, ``rig``: the rig of
:mod:`palpate.diagrams.exploration.rig` (robot, ``origin``, tissue, sensor chain, position
filter; the robot's state is relative to ``origin``, ``lift`` above the insertion point, so
``reset()`` puts the probe back there), around the follower's controller
:func:`cleft_controller` (``rig.ctrl``, 1 kHz) ::

    rig:  robot.p --> world = robot.p + origin --> tissue --> sensor chain --> f_sensed (1 kHz)
          robot.p --> the same filter as the force --> p_filtered
    ctrl: sm: target, speed --> ramp (TargetRamp) --> ramp.p + exc_p, ramp.v + exc_v, exc_a --> ct --> f (robot)
          est_p = p_filtered - p0, est_f = -f_sensed, reset --> est (ImpedanceEstimator, with bias) --> K
          K, sm.heading, monitor.step_length --> pred (LeastConstraint) --> direction, step, valid --> sm
          f_sensed, sm.cdir, sm.clen --> corr (ForceCorrector) --> step, direction, |P f| --> sm
          sm.node, sm.n_nodes, ... --> monitor (CleftMonitor): path length, cycling, remedy, done, node table

The state machine (modes; every number is a parameter of ``sm``)
-----------------------------------------------------------------
``insert``   ramp from ``lift`` above the start down to the start point along the
             plane normal at ``insert_speed``.
``relax``    hold ``relax`` s (the foam's stress relaxation after insertion,
             tau = 0.5 s).
``release``  the walls dragged the probe on its way in: they hold it at their
             sliding limit along the normal, and an excitation on top of that
             would make them slide. Ramp back along the normal at
             ``release_speed`` until the filtered normal force ``f . n`` is 0
             (the walls' shear unloaded), at most ``release_max``; where the
             ramp stopped becomes node 0 (Algorithm 2: ``p <- p_start``).
``settle``   hold ``settle`` s, the estimator in reset; latch the filtered position
             ``p0`` and force ``f0``.
``palpate``  the paper's excitation (``amplitude`` peak to peak, 0.1 mm; 0.8, 0.9,
             1.0 Hz on the local u, v, w axes of the plane) with velocity and
             acceleration feed-forward; the estimator gets ``p_filt - p0`` and
             ``-f_filt`` (the force the probe applies) and estimates the preload
             jointly with K, B, M. It ends once the estimator has converged and ``excite_min``
             s have passed, or at ``excite_max`` s. Then: the cleft test fails
             (``pred.valid`` = 0) -> ``settle`` and palpate again, at most
             ``retries`` times at one node, then -> ``lost``; the monitor says done (path length
             reached or node table full) -> ``finished``; else latch the predictor
             step ``target <- node + pred.step`` and ``heading <- pred.direction``
             (the sign rule's memory), reset the corrector (length ``mu_c``, no
             previous direction) -> ``predict``.
``predict``  ramp to the target at ``move_speed``; on arrival -> ``check``.
``check``    hold ``check`` s (the robot stops, the 38 ms filter chain fills). If
             ``|P f| <= eps_f`` or ``max_corrector_steps`` were made: the target is the
             new node -> ``settle``; else latch ``target <- target + corr.step`` (its
             bisection length and direction) -> ``correct``.
``correct``  ramp to the target; on arrival -> ``check``.
``lost``, ``finished``, ``force_limit`` (|f| > ``force_limit`` in any mode): terminal.

Choosing eps_f: above the force noise (3 sigma of the filtered force) and above
every in-plane force no correction can remove -- e.g. a preload's in-plane
part on the top surface of a slope, ``f_n * slope`` in a fixed plane of motion
(inside a slot the walls' forces are horizontal and balance on the centre
line). Below it every corrector runs to its bound and slides the probe along
the cleft (``CleftResult.corrector_saturated`` counts such nodes).

Node, path and errors. Node i is where the corrector ended (the commanded
position; the robot's static error there is below a micrometre in the plane).
``CleftResult.path`` holds every node, in world coordinates; ``error`` the
distance of every node to the true curve (``Cleft.distance_to_curve``);
``max_error`` and ``rms_error`` are over the *followed* nodes, those whose
palpation passed the cleft test (the node where the cleft was lost, past its
end, is reported but not counted). ``predicted`` are the predictor's targets
and ``predicted_error`` their distances (the sagitta of the path, before
correction).

Durations (defaults, simulated): insertion 0.5 s + relax 1.5 s + release
(up to 1 s); per node settle 0.3 s, excitation 5 s, predictor 0.2 s (1 mm at
5 mm/s), each check 0.06 s and each corrector step 0.05 s: about 5.9 s per
node (the walls' breakaway costs a corrector step or two at every node). The
5 s are the paper's three frequencies made orthogonal (4, 4.5 and 5 periods of
0.8, 0.9 and 1.0 Hz). The 45.6 mm foam cut at mu_p = 1 mm: 56 nodes (each step
gains mu_p less the walls' breakaway), 330 s simulated, about 1.7 s of wall
time with the shared table loop. The estimate always comes from the simulated
sensor data through the RLS.

Friction and cycling. The cleft's walls are tissue (``palpate.plants.cleft``):
they stick to the probe and hold it along the cleft with their shear
stiffness up to ``mu N`` (N their normal forces), then slide. A predictor
step shorter than the walls' breakaway displacement ``mu delta / r_s``
(delta their penetration, r_s the shear ratio) drags them elastically, and
the corrector, following the force, returns the probe near the previous node:
the paper's cycling (Fig. 13), here from the tissue itself wherever the walls
are sticky (``kidney_fissure``: 8 <= x <= 10 mm); the remedy's larger steps
break the friction. While the walls stick, palpation feels them along the
cleft with ``r_s = 2/3`` of their stiffness across it, so the cleft test
accepts an anisotropy up to 0.8 (bulk tissue is isotropic in the plane: 1).
"""


from .follower import CleftFollower, cleft_controller, cleft_diagram, cleft_machine, follow_cleft
from .model import follow_cleft_model
from .result import CleftResult
from .settings import CLEFT_ROBOT_COULOMB, MODES, REASONS, CleftSettings, phantom_start, phantom_tissue

__all__ = [
    "CleftSettings", "CleftResult", "CleftFollower", "follow_cleft", "follow_cleft_model",
    "cleft_machine", "cleft_controller", "cleft_diagram", "phantom_tissue", "phantom_start", "REASONS", "MODES",
    "CLEFT_ROBOT_COULOMB",
]
