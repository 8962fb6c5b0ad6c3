"""Frequency and stability analysis of diagrams through python-control.

* :mod:`.lti_export`: LTI blocks as ``control.StateSpace`` / ``control.TransferFunction``
  (:func:`block_system`, :func:`export`, :func:`lti_blocks`).
* :mod:`.linearization`: a diagram between ports as a named discrete ``control.StateSpace``,
  exact from the blocks' ``lti()`` or by finite differences of the compiled kernels
  (:func:`linearize`); multirate paths lifted to a common period on request.
* :mod:`.response`: :func:`frequency_response`, :func:`margins` and :func:`poles` as
  plain data, plotted by python-control.
* :mod:`.loop_at_a_time`: :func:`loop_margins`, every loop of a cascade cut alone with
  the others closed (:class:`LoopMargins`).
* :mod:`.sensitivities`: :func:`sensitivity` and :func:`complementary_sensitivity` at a
  point (:class:`ClosedLoopResponse`); :mod:`.robustness`: :func:`disk_margins`.
* :mod:`.loop_charts`: margins marked on a Bode plot, :func:`nichols` and :func:`nyquist`.
* :mod:`.ports` and :mod:`.jacobian`: how ports are named and found on paths, and
  the finite differences of one block's kernels.

python-control is imported only here: ``import diagrams`` stays light.
"""

from .lti_export import block_system, export, lti_blocks, transfer_function
from .jacobian import FD_STEP, block_jacobian
from .linearization import LinearizationInfo, linearize
from .ports import signal_label
from .response import FrequencyResponse, Margins, Poles, evaluate, frequency_response, margins, poles
from .loop_at_a_time import LoopMargins, loop_margins
from .sensitivities import ClosedLoopResponse, complementary_sensitivity, sensitivity
from .robustness import DiskMargins, disk_margins
from .loop_charts import nichols, nyquist

__all__ = [
    "block_system", "export", "lti_blocks", "transfer_function",
    "linearize", "LinearizationInfo", "signal_label", "FD_STEP", "block_jacobian",
    "frequency_response", "margins", "poles", "evaluate", "FrequencyResponse", "Margins", "Poles",
    "loop_margins", "LoopMargins", "sensitivity", "complementary_sensitivity", "ClosedLoopResponse",
    "disk_margins", "DiskMargins", "nichols", "nyquist",
]
