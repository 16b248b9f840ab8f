"""The NumPy tape of SX Functions: values against CasADi's virtual machine, enclosures
against dense sampling of the box."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from prs3opt.expressions import expression_function
from prs3opt.model.dynamics import LOAD_SIZE
from prs3opt.tape import Tape, TapeError

#: Every function and operator of the expression language, alone and composed.
EXPRESSIONS = [
    "sin(3*t) + cos(2*t)", "tan(t)", "asin(t/4)", "acos(t/4)", "atan(5*t)", "atan2(t, 2)",
    "atan2(1 - t, t + 0.5)", "exp(t)", "log(t + 3)", "sqrt(t + 3)", "abs(t - 0.3)", "tanh(4*t)",
    "min(t, 0.2, -t)", "max(t**2, 0.5)", "t**3 - t", "(t + 3)**0.7", "t**t", "1/(t - 0.1)",
    "-t**2 + 2*t*sin(t)", "exp(-((t - 0.4)/0.01)**2)", "sin(t)*cos(t) - sin(t)**2",
    "max(0, 1 - abs(t - 0.2)/0.05)", "(t - 1)**-2", "sin(40*t)**2 * t",
]


def _vm(fun: ca.Function, args: list[np.ndarray]) -> list[np.ndarray]:
    n = args[0].shape[0]
    out = fun.map(n)(*[a.T for a in args])
    out = out if isinstance(out, tuple | list) else [out]
    return [np.asarray(o).T.reshape(n, -1) for o in out]


def test_model_functions_match_the_virtual_machine(robot, rng):
    n = 500
    q = rng.uniform([-0.05, -0.4, -0.4], [0.05, 0.4, 0.4], size=(n, 3))
    q[:5] = [[0.0, 1.5, 1.5]] * 5  # unreachable: NaN in both
    states = [rng.normal(size=(n, 3)) for _ in range(3)]
    loads = rng.normal(size=(n, LOAD_SIZE))
    inputs = {"kinematics": (q,), "derivatives": (q, *states),
              "inverse_dynamics": (q, states[0], states[1], loads),
              "forward_dynamics": (q, states[0], 50 * states[1], loads),
              "mass_matrix": (q, loads), "energy": (q, states[0], loads)}
    for name, args in inputs.items():
        got = robot.tape(name)(*args)
        want = _vm(robot.function(name), list(args))
        for g, w in zip(got, want, strict=True):
            assert g.shape == w.shape
            assert np.array_equal(np.isnan(g), np.isnan(w)), name
            ok = ~np.isnan(w)
            assert np.all(np.abs(g[ok] - w[ok]) <= 1e-13 * np.maximum(1.0, np.abs(w[ok]))), name


def test_broadcast_inputs_and_blocks(robot, rng, monkeypatch):
    from prs3opt import tape as tape_module

    monkeypatch.setattr(tape_module, "SAMPLES_PER_BLOCK", 7)  # several blocks
    q = rng.uniform(-0.05, 0.05, size=(30, 3))
    dq = rng.normal(size=(30, 3))
    load = rng.normal(size=LOAD_SIZE)  # one load for every sample
    got = Tape(robot.function("inverse_dynamics"))(q, dq, dq, load)[0]
    want = _vm(robot.function("inverse_dynamics"), [q, dq, dq, np.tile(load, (30, 1))])[0]
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)


def test_load_sensitivity_is_the_exact_derivative(robot, rng):
    """The forces are affine in the wrench: F(load + e_i) - F(load) is column i of B."""
    q = rng.uniform(-0.05, 0.05, size=(4, 3))
    dq, ddq = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    load = rng.normal(size=(4, LOAD_SIZE))
    b = robot.tape("load_sensitivity")(q, dq, ddq, load)[0].reshape(4, LOAD_SIZE, 3)
    f0 = robot.evaluate("inverse_dynamics", q, dq, ddq, load, compiled=False)[0]
    for i in range(10, 22):  # the wrench's force and moment entries, world and platform
        step = load.copy()
        step[:, i] += 1.0
        f1 = robot.evaluate("inverse_dynamics", q, dq, ddq, step, compiled=False)[0]
        np.testing.assert_allclose(f1 - f0, b[:, i, :], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("text", EXPRESSIONS)
def test_values_match_the_virtual_machine(text, rng):
    f = expression_function(text, where="test")
    t = rng.uniform(-2.0, 2.0, size=(200, 1))
    got = Tape(f)(t)[0]
    want = _vm(f, [t])[0]
    assert np.array_equal(np.isnan(got), np.isnan(want))
    ok = ~np.isnan(want)
    np.testing.assert_allclose(got[ok], want[ok], rtol=1e-14, atol=1e-300)


@pytest.mark.parametrize("text", EXPRESSIONS)
def test_enclosures_hold_every_sampled_value_and_shrink(text, rng):
    f = expression_function(text, where="test")
    tape = Tape(f)
    centre = rng.uniform(-1.0, 1.0, size=40)
    for width in (1.0, 1e-2, 1e-5):
        lo_t, hi_t = centre - width / 2, centre + width / 2
        (lo,), (hi,) = tape.enclose([lo_t[:, None]], [hi_t[:, None]])
        s = np.linspace(lo_t, hi_t, 401)  # (401, 40)
        v = _vm(f, [s.reshape(-1, 1)])[0].reshape(401, 40)
        defined = ~np.isnan(v)
        slack = 1e-12 * np.maximum(1.0, np.abs(v))
        assert np.all(~defined | (v >= lo[:, 0] - slack)), (text, width)
        assert np.all(~defined | (v <= hi[:, 0] + slack)), (text, width)
        if width == 1e-5:  # it tends to the value, linearly (Lipschitz) with the width
            good = defined.all(axis=0) & np.isfinite(hi[:, 0] - lo[:, 0])
            scale = np.maximum(1.0, np.abs(v).max(axis=0))
            spread = np.ptp(v, axis=0)
            assert good.sum() >= 15, text
            assert np.all((hi[good, 0] - lo[good, 0])
                          <= 10 * spread[good] + 200 * width * scale[good]), text


@pytest.mark.parametrize(("text", "lo_t", "hi_t", "expect"), [
    ("tan(t)", 1.5, 1.7, (-np.inf, np.inf)),
    ("1/t", -1.0, 1.0, (-np.inf, np.inf)),
    ("sqrt(t)", -1.0, 1.0, (-np.inf, np.inf)),
    ("asin(t)", 0.5, 1.5, (-np.inf, np.inf)),
    ("log(t)", 0.0, 1.0, (-np.inf, 0.0)),
    ("sin(t)", 0.0, 7.0, (-1.0, 1.0)),
    ("t**2", -1.0, 2.0, (0.0, 4.0)),
    ("abs(t)", -3.0, 2.0, (0.0, 3.0)),
    ("atan2(t, -1)", -1.0, 1.0, (-np.pi, np.pi)),
    ("t**-1", 1.0, 2.0, (0.5, 1.0)),
])
def test_enclosures_at_poles_domains_and_extremes(text, lo_t, hi_t, expect):
    tape = Tape(expression_function(text, where="test"))
    (lo,), (hi,) = tape.enclose([np.array([[lo_t]])], [np.array([[hi_t]])])
    assert (float(lo[0, 0]), float(hi[0, 0])) == pytest.approx(expect)


def test_unknown_operation_is_refused():
    x = ca.SX.sym("x")
    with pytest.raises(TapeError, match="not supported"):
        Tape(ca.Function("f", [x], [ca.erf(x)]))


@pytest.mark.parametrize(("text", "lo_t", "hi_t"), [
    ("tanh(sqrt(t))", -1.0, 1.0),         # a bounded function of an undefined value
    ("sin(log(t))", -1.0, 1.0),
    ("1 + atan(asin(t))", 0.5, 1.5),
    ("cos((t - 1)**0.5)", 0.0, 2.0),
    ("-20 + 10*tanh(sqrt(cos(2000*pi*t)))", 0.0001, 0.0004),  # between two 1 kHz samples
])
def test_a_domain_left_anywhere_leaves_the_enclosure_unbounded(text, lo_t, hi_t):
    f = expression_function(text, where="test")
    s = np.linspace(lo_t, hi_t, 1001)[:, None]
    assert np.isnan(_vm(f, [s])[0]).any()  # the value is undefined in the box
    tape = Tape(f)
    (lo,), (hi,) = tape.enclose([np.array([[lo_t]])], [np.array([[hi_t]])])
    assert (float(lo[0, 0]), float(hi[0, 0])) == (-np.inf, np.inf)


@pytest.mark.parametrize(("text", "lo_t", "hi_t", "expect"), [
    ("max(0, sqrt(t))", -1.0, 1.0, (0.0, np.inf)),  # fmax takes 0 where sqrt is NaN
    ("0*sqrt(t)", -1.0, 1.0, (0.0, 0.0)),            # CasADi's 0 * x is 0 (simplified)
    ("tanh(sqrt(t))", 0.0, 1.0, (0.0, np.tanh(1.0))),
])
def test_an_operation_defined_over_the_box_keeps_its_bound(text, lo_t, hi_t, expect):
    f = expression_function(text, where="test")
    s = np.linspace(lo_t, hi_t, 1001)[:, None]
    assert not np.isnan(_vm(f, [s])[0]).any()
    (lo,), (hi,) = Tape(f).enclose([np.array([[lo_t]])], [np.array([[hi_t]])])
    assert (float(lo[0, 0]), float(hi[0, 0])) == pytest.approx(expect)


@pytest.mark.parametrize("name", ["circumduction", "dorsiflexion_plantarflexion",
                                  "inversion_eversion_anatomical", "paper_eq24"])
def test_a_reference_s_long_evaluation_is_the_virtual_machine_s(name):
    """From TAPE_SAMPLES samples on, Reference.evaluate runs the tape: the same values as
    CasADi's virtual machine, bit for bit (sines, the ankle's pivot and its if_else), and
    kept evaluations come back as equal copies."""
    from prs3opt import reference as reference_module
    from prs3opt.exercise import load_exercise
    from prs3opt.plan import build_problem

    ref = build_problem(load_exercise(name), mode="time_optimal")[0].reference  # the ankle's
    t = np.sort(np.random.default_rng(5).uniform(0.0, ref.duration,
                                                 reference_module.TAPE_SAMPLES + 37))
    got = ref.evaluate(t)
    vm = [np.asarray(o).T for o in ref.function.map(t.size)(t.reshape(1, -1))]
    for a, b in zip(got, vm, strict=True):
        assert np.array_equal(a, b)
    again = ref.evaluate(t)
    for a, b in zip(got, again, strict=True):
        assert np.array_equal(a, b) and a is not b
