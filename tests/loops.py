"""The tests' feedback loops: a reference minus the loop's last output drives a chain of blocks."""

from palpate.blocks import Sum
from palpate.diagrams import Diagram


def feedback_loop(d: Diagram, ref, forward: dict, *, sum_name: str = "err") -> Diagram:
    """Add to ``d`` the loop ``ref - last -> first -> ... -> last`` and return ``d``.

    ``ref`` is a ``(name, block)`` pair whose ``y`` is the reference, or the name of an
    exported input of width 1. ``forward`` maps names to blocks in chain order: each
    block's ``y`` feeds the next one's ``u``, the first is fed by the Sum("+-")
    ``sum_name`` and the last is subtracted from the reference.
    """
    names = list(forward)
    if not isinstance(ref, str):
        d.add(*ref)
    d.add(sum_name, Sum("+-"))
    for name, block in forward.items():
        d.add(name, block)
    if isinstance(ref, str):
        d.export_input(ref, f"{sum_name}.u1", width=1)
    else:
        d.connect(f"{ref[0]}.y", f"{sum_name}.u1")
    d.connect(f"{names[-1]}.y", f"{sum_name}.u2")
    for source, sink in zip([sum_name] + names[:-1], names):
        d.connect(f"{source}.y", f"{sink}.u")
    return d
