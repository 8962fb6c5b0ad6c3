"""The LTI kernels at the small sizes, unrolled, against the same kernels with their sizes as data, and scipy.

The four LTI blocks take every size from an array's size (state-space n = x.size // 2, m, q;
transfer-function order L = x.size // w), so a compiled loop, which writes a kind's small sizes
into its source as literals (every size in the specialized loop), compiles them unrolled for
each block's own sizes. Over state sizes 1 to 6, one specialized diagram (every size a literal)
must equal :func:`palpate.blocks.testing.run_block` (the kernels called with run-time sizes: the
general loops) bit for bit, since the arithmetic is the same in the same order, and both must
equal ``scipy.signal.dlsim`` within 1e-12 of the trajectory's largest value.
"""

import warnings

import numpy as np
import pytest
import scipy.signal

from palpate.blocks import (DiscreteStateSpace, DiscreteTransferFunction, Playback, StateSpace,
                            TransferFunction)
from palpate.blocks.testing import run_block
from palpate.diagrams import Diagram
from palpate.diagrams.compiler import sizes_read

DT = 1e-3
TICKS = 200
SIZES = range(1, 7)
RELATIVE = 1e-12
"""Largest difference to dlsim, relative to the trajectory's largest magnitude (measured: below 2e-15)."""


def _stable(rng, n, radius=0.9):
    A = rng.normal(size=(n, n))
    return A * (radius / np.max(np.abs(np.linalg.eigvals(A))))


def _poles_to_den(rng, order, radius=0.9):
    """A monic real polynomial in z^-1 with roots inside ``radius`` (conjugate pairs and reals)."""
    roots = []
    while len(roots) < order:
        r, phi = radius * rng.uniform(0.2, 1.0), rng.uniform(0.1, 3.0)
        roots += [r * np.exp(1j * phi), r * np.exp(-1j * phi)] if order - len(roots) >= 2 else [r * np.cos(phi)]
    return np.real(np.poly(roots))


def _dlsim_tf(num, den, u):
    """dlsim of ``num/den`` (equal lengths: the coefficients of z and of z^-1 alike) on each column of ``u``."""
    with warnings.catch_warnings():          # a leading zero of num (no feedthrough) is not ill-conditioning
        warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
        return np.column_stack([scipy.signal.dlsim((num, den, DT), u[:, [c]])[1][:, 0] for c in range(u.shape[1])])


def _cases():
    """name -> (block, input port width, scipy reference of its output for input rows u)."""
    rng = np.random.default_rng(28)
    cases = {}
    for n in SIZES:
        m, q, with_d = 1 + n % 2, 1 + (n + 1) % 2, n % 2 == 1
        A, B, C = _stable(rng, n), rng.normal(size=(n, m)), rng.normal(size=(q, n))
        D = rng.normal(size=(q, m)) if with_d else np.zeros((q, m))
        x0 = rng.normal(size=n)

        def dss_ref(u, A=A, B=B, C=C, D=D, x0=x0):
            return scipy.signal.dlsim((A, B, C, D, DT), u, x0=x0)[1]

        cases[f"dss{n}"] = (DiscreteStateSpace(A, B, C, D, x0=x0), m, dss_ref)
        den = _poles_to_den(rng, n)
        num = rng.normal(size=n + 1)
        if n % 2 == 1:
            num[0] = 0.0                            # strictly proper: no feedthrough
        w = 1 + n % 2

        cases[f"dtf{n}"] = (DiscreteTransferFunction(num, den, width=w), w,
                            lambda u, num=num, den=den: _dlsim_tf(num, den, u))
    Ac = _stable(rng, 3, radius=40.0) - 60.0 * np.eye(3)         # continuous, poles near -60 rad/s
    Bc, Cc, Dc = rng.normal(size=(3, 2)), rng.normal(size=(2, 3)), rng.normal(size=(2, 2))

    def ss_ref(u):
        Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((Ac, Bc, Cc, Dc), DT, method="bilinear")
        return scipy.signal.dlsim((Ad, Bd, Cd, Dd, DT), u)[1]

    cases["ss3_bilinear"] = (StateSpace(Ac, Bc, Cc, Dc, method="bilinear"), 2, ss_ref)
    den = np.poly(-rng.uniform(200.0, 800.0, size=2))
    num = rng.normal(size=2) * den[1:]           # each power of s weighted as den's: a gain of order 1

    def tf_ref(u):
        numd, dend, _ = scipy.signal.cont2discrete((num, den), DT, method="zoh")
        return _dlsim_tf(np.ravel(numd), dend, u)

    cases["tf2_zoh"] = (TransferFunction(num, den, method="zoh"), 1, tf_ref)
    return cases


CASES = _cases()


def _inputs(width):
    return np.random.default_rng(width).normal(size=(TICKS, width))


@pytest.fixture(scope="module")
def specialized_run():
    """Every case in one diagram, compiled once, specialized (all sizes literal): ``{case: y rows}``."""
    d = Diagram(dt=DT)
    for width in (1, 2):
        d.add(f"src{width}", Playback(_inputs(width)))
    for name, (block, width, _) in CASES.items():
        d.add(name, block)
        d.connect(f"src{width}.y", f"{name}.u")
    sim = d.compile(log=[f"{name}.y" for name in CASES], specialize=True)
    assert sim.specialized
    res = sim.run(steps=TICKS)
    return {name: res[f"{name}.y"] for name in CASES}


@pytest.mark.parametrize("name", list(CASES))
def test_unrolled_kernels_equal_the_general_loops_bit_for_bit(specialized_run, name):
    block, width, _ = CASES[name]
    general = run_block(block, {"u": _inputs(width)}).outputs["y"]
    np.testing.assert_array_equal(specialized_run[name], general)


@pytest.mark.parametrize("name", list(CASES))
def test_unrolled_kernels_equal_dlsim(specialized_run, name):
    _, width, reference = CASES[name]
    ref = np.asarray(reference(_inputs(width))).reshape(TICKS, -1)
    got = specialized_run[name]
    assert got.shape == ref.shape
    assert np.max(np.abs(got - ref)) <= RELATIVE * np.max(np.abs(ref))


@pytest.mark.parametrize("block_class", [DiscreteStateSpace, StateSpace, DiscreteTransferFunction, TransferFunction])
def test_every_size_comes_from_an_array_the_loop_makes_literal(block_class):
    """The state's size among them: a transfer function's order is no longer read from its parameters."""
    assert sizes_read(block_class.output) == {"x", "u", "y"} - ({"u"} if "Transfer" in block_class.__name__ else set())
    assert sizes_read(block_class.update) == {"x", "u"}
