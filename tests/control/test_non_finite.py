"""A NaN or inf never reaches a command: DMC, QDMC and PID refuse it alike and change nothing.

Every controller (DMC on its C, numba and NumPy code; QDMC on the dual
solver and on daqp; PID) gets a non-finite measurement or reference at
sample 100 of a closed loop against a step-response model plant.  It must
raise MeasurementError naming the element, leave every piece of its state
as it was, and go on from sample 101 with exactly the commands of a run
that skipped sample 100 and held its command.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualarm import DualArmError, MeasurementError
from dualarm.control import DMC, PID, QDMC, _qp
from dualarm.control._kernels import STEP_NON_FINITE, dmc_ws_step
from dualarm.robot import servo_discretisation

T = 1e-3
N, P, M = 120, 50, 10
BAD_AT = 100
SAMPLES = 260


def servo_step(n: int, delay: int = 2) -> np.ndarray:
    """Unit step response of an 8 Hz, damping 0.7 position servo followed by a measurement delay, (n,)."""
    phi, gam = servo_discretisation(2 * math.pi * 8.0, 0.7, T)
    x = np.zeros(2)
    out = np.empty(n + delay)
    for i in range(n + delay):
        x = phi @ x + gam
        out[i] = x[0]
    return np.r_[np.zeros(delay), out][:n]


S = servo_step(N)
A3 = np.zeros((N, 3, 3))
for _i in range(3):
    A3[:, _i, _i] = S
# the plant is the model with a weak coupling of x into y, so that the feedback corrections are not zero
PLANT = A3.copy()
PLANT[:, 1, 0] = 0.05 * S


class ModelPlant:
    """A step-response plant: a move du at sample k adds ``a[i] @ du`` to y(k+1+i), the last value held."""

    def __init__(self, a: np.ndarray):
        self.a = a
        self.future = np.zeros((a.shape[0], a.shape[1]))  # y(k+1), y(k+2), ...
        self.y = np.zeros(a.shape[1])
        self.u = np.zeros(a.shape[2])

    def apply(self, u) -> None:
        u = np.asarray(u, dtype=float)
        du, self.u = u - self.u, u.copy()
        self.future += self.a @ du
        self.y = self.future[0].copy()
        self.future = np.vstack([self.future[1:], self.future[-1:]])


def reference_rows(n: int) -> np.ndarray:
    """y_r(0..n): a sine on x, a step on y, a ramp on z (m)."""
    k = np.arange(n)
    return np.column_stack([0.01 * np.sin(2 * np.pi * k / 400), np.where(k >= 20, -0.004, 0.0), 2e-5 * k])


REF = reference_rows(SAMPLES + P + 2)


def measurement_noise(k: int) -> np.ndarray:
    """A small deterministic disturbance on the measurement (m)."""
    return 1e-4 * np.array([math.sin(0.37 * k), math.cos(0.21 * k), math.sin(0.05 * k + 1.0)])


CONTROLLERS = {
    "dmc-c": lambda: DMC(A3, P, M, Q=1.0, R=0.05),
    "dmc-numba": lambda: DMC(A3, P, M, Q=1.0, R=0.05, backend="numba"),
    "dmc-numpy": lambda: DMC(A3, P, M, Q=1.0, R=0.05, backend="numpy"),
    "dmc-soft": lambda: DMC(A3, P, M, Q=1.0, R=0.05, alpha=0.6),
    "qdmc-dual": lambda: QDMC(A3, P, M, Q=1.0, R=0.05, du_max=1e-3, u_min=-0.02, u_max=0.02, solver="dual"),
    "qdmc-daqp": lambda: QDMC(A3, P, M, Q=1.0, R=0.05, du_max=1e-3, u_min=-0.02, u_max=0.02, solver="daqp"),
    "pid": lambda: PID(0.6, 40.0, 0.002, T, n_axes=3, du_max=2e-3),
}

# after the bad sample, the largest tracking error over the last 60 samples (m): the measurement's
# 0.1 mm disturbance for the predictive controllers; the PID lags the sine
TRACK_TOL = {name: 3e-4 for name in CONTROLLERS} | {"pid": 5e-3}

# (which argument, where, value) -> the message
BAD = {
    "y-nan": ("y_measured", (2,), np.nan, "y_measured[2] is nan"),
    "y-inf": ("y_measured", (0,), np.inf, "y_measured[0] is inf"),
    "y--inf": ("y_measured", (1,), -np.inf, "y_measured[1] is -inf"),
    "ref-inf": ("reference", (13, 1), np.inf, "reference[13, 1] is inf"),
    "ref-nan": ("reference", (0, 0), np.nan, "reference[0, 0] is nan"),
    "ref--inf": ("reference", (P - 1, 2), -np.inf, f"reference[{P - 1}, 2] is -inf"),
}


def snapshot(obj, depth: int = 0) -> dict:
    """Every array and number the controller holds (and its QP pack's), copied."""
    out = {}
    for name, v in vars(obj).items():
        if isinstance(v, np.ndarray):
            out[name] = v.copy()
        elif isinstance(v, (bool, int, float, np.integer, np.floating)):
            out[name] = v
        elif isinstance(v, _qp.QDMCPack) and depth == 0:
            out[name] = snapshot(v, 1)
    return out


def assert_same_state(a: dict, b: dict, path: str = "") -> None:
    assert set(a) == set(b), path
    for k in a:
        if isinstance(a[k], dict):
            assert_same_state(a[k], b[k], f"{path}{k}.")
        elif isinstance(a[k], np.ndarray):
            # bit for bit, NaN where NaN was (a QDMC's unused slots)
            assert a[k].shape == b[k].shape and a[k].tobytes() == b[k].tobytes(), f"{path}{k} changed"
        else:
            assert a[k] == b[k], f"{path}{k}: {a[k]!r} -> {b[k]!r}"


def closed_run(make, bad: str | None, skip_at: int | None = None):
    """The closed loop; at BAD_AT the controller is offered a bad sample (and the command is held), or the step is skipped."""
    ctrl = make()
    ctrl.reset(np.zeros(3), np.zeros(3))
    plant = ModelPlant(PLANT)
    u = np.zeros(3)
    cmds = np.empty((SAMPLES, 3))
    ys = np.empty((SAMPLES, 3))
    err = None
    for k in range(SAMPLES):
        y = plant.y + measurement_noise(k)
        ref = np.ascontiguousarray(REF[k + 1 : k + 1 + P])
        if k == BAD_AT and bad is not None:
            arg, where, value, _ = BAD[bad]
            y_b, ref_b = y.copy(), ref.copy()
            (y_b if arg == "y_measured" else ref_b)[where] = value
            before = snapshot(ctrl)
            with pytest.raises(MeasurementError) as ei:
                ctrl.step(y_b, ref_b)
            err = ei.value
            assert_same_state(before, snapshot(ctrl))
        elif k != skip_at:
            u = np.asarray(ctrl.step(y, ref), dtype=float)
        cmds[k] = u  # a refused or skipped sample holds the last command
        ys[k] = plant.y
        plant.apply(u)
    return cmds, ys, err, ctrl


@pytest.mark.parametrize("bad", sorted(BAD))
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_a_bad_sample_is_refused_and_the_run_goes_on_as_if_it_had_been_skipped(name, bad):
    if name == "dmc-c":
        assert CONTROLLERS[name]().kernel == "c"  # the extension is built by every install
    cmds, ys, err, ctrl = closed_run(CONTROLLERS[name], bad)
    ref_cmds, _, _, ref_ctrl = closed_run(CONTROLLERS[name], None, skip_at=BAD_AT)
    # one named error, with the element in the message
    assert str(err) == BAD[bad][3]
    assert err.argument == BAD[bad][0]
    assert isinstance(err, ValueError) and isinstance(err, DualArmError) and err.exit_code == 3
    # from sample 101 on the same commands, to the last bit, as the run that never saw the bad sample
    assert np.all(np.isfinite(cmds))
    np.testing.assert_array_equal(cmds, ref_cmds)
    assert ctrl.k == ref_ctrl.k == SAMPLES - 1
    if isinstance(ctrl, QDMC):
        assert (ctrl.solves, ctrl.fallbacks) == (ref_ctrl.solves, ref_ctrl.fallbacks)
        assert ctrl.fallbacks == 0  # refused, not solved and not caught by the limits
    # and the run is a real closed loop that went on normally: it tracks the reference after the bad sample
    assert np.max(np.abs(ys[-60:] - REF[SAMPLES - 60 : SAMPLES])) < TRACK_TOL[name]


@pytest.mark.parametrize("name", ["dmc-c", "dmc-numba", "dmc-numpy", "qdmc-dual", "qdmc-daqp", "pid"])
def test_the_bad_sample_would_have_changed_the_run(name):
    """The test above is not vacuous: taking sample 100 normally gives other commands than skipping it."""
    taken = closed_run(CONTROLLERS[name], None)[0]
    skipped = closed_run(CONTROLLERS[name], None, skip_at=BAD_AT)[0]
    np.testing.assert_array_equal(taken[:BAD_AT], skipped[:BAD_AT])
    assert np.max(np.abs(taken[BAD_AT:] - skipped[BAD_AT:])) > 1e-9


def test_scalar_and_list_inputs_are_refused_the_same_way():
    siso = DMC(S, P, M, R=0.05)
    siso.reset(0.0, 0.0)
    siso.step(0.0, np.zeros(P))
    before = snapshot(siso)
    with pytest.raises(MeasurementError, match=r"^y_measured is nan$"):
        siso.step(float("nan"), np.zeros(P))
    with pytest.raises(MeasurementError, match=r"^reference\[7\] is inf$"):
        siso.step(0.0, [0.0] * 7 + [math.inf] + [0.0] * (P - 8))
    with pytest.raises(MeasurementError, match=r"^reference is -inf$"):
        siso.step(0.0, -math.inf)  # a constant set point
    assert_same_state(before, snapshot(siso))
    for name in ("dmc-c", "qdmc-dual", "pid"):
        c = CONTROLLERS[name]()
        c.step(np.zeros(3), np.zeros((P, 3)))
        before = snapshot(c)
        with pytest.raises(MeasurementError, match=r"^y_measured\[1\] is nan$"):
            c.step([0.0, math.nan, 0.0], np.zeros((P, 3)).tolist())
        with pytest.raises(MeasurementError, match=r"^reference\[2\] is inf$"):
            c.step([0.0, 0.0, 0.0], [0.0, 0.0, math.inf])  # a (ny,) set point
        # Fortran-ordered and read-only arrays take the converting path: refused alike
        r = np.asfortranarray(np.zeros((P, 3)))
        r[4, 0] = math.nan
        with pytest.raises(MeasurementError, match=r"^reference\[4, 0\] is nan$"):
            c.step(np.zeros(3), r)
        y = np.array([math.inf, 0.0, 0.0])
        y.flags.writeable = False
        with pytest.raises(MeasurementError, match=r"^y_measured\[0\] is inf$"):
            c.step(y, np.zeros((P, 3)))
        assert_same_state(before, snapshot(c))


def test_a_shape_error_still_comes_first():
    c = CONTROLLERS["dmc-c"]()
    with pytest.raises(DualArmError, match="y_measured: must have 3 elements") as ei:
        c.step(np.array([math.nan, 0.0]), np.zeros((P, 3)))
    assert not isinstance(ei.value, MeasurementError)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_the_compiled_kernels_refuse_before_they_change_anything(value):
    """The kernels themselves: a status, and the workspace untouched (bit for bit), wherever the bad value is."""
    from dualarm.control._cdmc import step as c_step

    dmc = CONTROLLERS["dmc-numba"]()
    rng = np.random.default_rng(3)
    for _ in range(30):  # a workspace in the middle of a run
        dmc.step(rng.normal(size=3) * 1e-3, rng.normal(size=(P, 3)) * 1e-3)
    qd = CONTROLLERS["qdmc-dual"]()
    for _ in range(30):
        qd.step(rng.normal(size=3) * 1e-3, rng.normal(size=(P, 3)) * 1e-2)
    F0, I0 = qd._F.copy(), qd._I.copy()
    ws0 = dmc._ws.copy()
    places = [("y", i) for i in range(3)] + [("w", i) for i in (0, 1, 76, 3 * P - 1)]
    for where, i in places:
        y, w = np.zeros(3), np.zeros((P, 3))
        (y if where == "y" else w.reshape(-1))[i] = value
        assert dmc_ws_step(dmc._ws, w, y) == STEP_NON_FINITE
        assert c_step(dmc._ws, w, y) is False
        assert dmc._ws.tobytes() == ws0.tobytes()
        assert _qp.qdmc_kernel(qd._F, qd._I, w, y) == _qp.NON_FINITE
        assert qd._F.tobytes() == F0.tobytes() and qd._I.tobytes() == I0.tobytes()
    # and a good sample goes through both DMC kernels alike
    y, w = np.full(3, 1e-3), np.full((P, 3), 2e-3)
    ws_c = dmc._ws.copy()
    assert dmc_ws_step(dmc._ws, w, y) == 0
    assert c_step(ws_c, w, y) is not None
    assert ws_c.tobytes() == dmc._ws.tobytes()
