"""Every unconstrained formulation's first move against ours, at one mid-run state."""

from __future__ import annotations

import warnings

import numpy as np
from dualarm.control import DMC

from harness import have, quiet_stdout
from peers_mpc import DoMPC, PyControlMPC
from peers_qp import CvxpyOSQP
from peers_textbook import TextbookDMC
from problem import (
    BIG,
    NAX,
    OSQP_TIGHT,
    Q_W,
    R_W,
    M,
    P,
    Plant,
    free_from_state,
    free_response_maps,
)


def unconstrained_first_moves(a: np.ndarray, r: np.ndarray, names: list[str], mid: int) -> dict:
    """First move of every unconstrained formulation at two states, against ours.

    State 1: rest at 0, sample 0.  State 2: sample ``mid`` of our DMC's closed
    loop.  The DMC-form peers (textbook, cvxpy, OSQP, daqp) get our free
    response at that sample; the state-space ones (do-mpc) get the plant
    state and are compared with our first-move gain applied to the exact free
    response of that state (our closed-loop move differs from it only by the
    N = 300 model truncation, reported separately).
    """
    ours = DMC(a, P, M, Q=Q_W, R=R_W)
    txt = TextbookDMC(a, P, M, Q_W, R_W)
    states = []
    plant = Plant()
    ours.reset(np.zeros(NAX), np.zeros(NAX))
    txt.reset()
    u_prev = np.zeros(NAX)
    max_txt = 0.0
    max_trunc, k_trunc = 0.0, 0
    Ox, Gu = free_response_maps()
    for k in range(mid + 1):
        y = plant.y
        ref = r[k + 1 : k + 1 + P]
        x = plant.state
        u = ours.step(y, ref)
        txt.step(y, ref)
        max_txt = max(max_txt, float(np.max(np.abs(ours.last_move - txt.last_move))))
        # what ours' gain does with the exact free response of this state (an exact-model MPC)
        du_ex = ours._K1 @ (ref.reshape(-1) - (Ox @ x + Gu @ u_prev))
        dt = float(np.max(np.abs(ours.last_move - du_ex)))
        if dt > max_trunc:
            max_trunc, k_trunc = dt, k
        if k in (0, mid):
            w = ref.reshape(-1)
            free = ours.free_response.reshape(-1)
            du = ours.last_move.copy()
            du_exact = ours._K1 @ (w - free_from_state(x, u_prev))
            states.append({"k": k, "x": x, "u_prev": u_prev.copy(), "free": free, "w": w, "du": du,
                           "du_exact": du_exact, "du_text": txt.last_move.copy()})
        u_prev = np.asarray(u, float).copy()
        plant.step(u)
    out: dict = {"states": [s["k"] for s in states], "peers": {}}
    out["peers"]["textbook numpy DMC"] = {
        "max_abs_diff": max(float(np.max(np.abs(s["du_text"] - s["du"]))) for s in states),
        "max_abs_diff_closed_loop": max_txt,
        "how": f"same closed loop, all {mid + 1} samples",
    }
    out["model_truncation"] = {"at_mid": float(np.max(np.abs(states[-1]["du"] - states[-1]["du_exact"]))), "max_closed_loop": max_trunc, "worst_sample": k_trunc}
    H = txt.H
    AtQ = txt.AtQ
    n = M * NAX

    def record(name, fn, how, exact=False, only_first=False):
        diffs = []
        for s in states[:1] if only_first else states:
            du = np.asarray(fn(s), float)
            ref_du = s["du_exact"] if exact else s["du"]
            diffs.append(float(np.max(np.abs(du - ref_du))))
        out["peers"][name] = {"max_abs_diff": max(diffs), "per_state": diffs, "how": how}

    if "daqp" in names or "daqp-model" in names:
        import daqp

        def f_daqp(s):
            x, _, flag, _ = daqp.solve(H, -AtQ @ (s["w"] - s["free"]), np.zeros((0, n)), np.full(n, BIG), np.full(n, -BIG), np.zeros(n, dtype=np.int32))
            return np.asarray(x)[:NAX]

        record("daqp (no constraints)", f_daqp, "daqp.solve, bounds +-1e30")
    if "osqp" in names and have("osqp"):
        import osqp
        import scipy.sparse as sp

        def f_osqp(s):
            solver = osqp.OSQP()
            solver.setup(sp.triu(sp.csc_matrix(H), format="csc"), -AtQ @ (s["w"] - s["free"]), sp.eye(n, format="csc"),
                         np.full(n, -np.inf), np.full(n, np.inf), **OSQP_TIGHT)
            with quiet_stdout():
                return solver.solve().x[:NAX]

        record("OSQP (no constraints)", f_osqp, "osqp API, eps 1e-10, polished")
    if "cvxpy" in names and have("cvxpy") and have("osqp"):
        cv = CvxpyOSQP(a, P, M, Q_W, R_W, settings=OSQP_TIGHT)

        def f_cv(s):
            with quiet_stdout():
                return cv.solve_at(s["free"], s["w"], s["u_prev"])[:NAX]

        record("cvxpy + OSQP (no constraints)", f_cv, "cvxpy, OSQP eps 1e-10, polished")
    if "do-mpc" in names and have("do_mpc"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dm = DoMPC(r, constrained=False, ipopt_opts={"ipopt.tol": 1e-12})

        def f_dm(s):
            dm.reset(s["x"], s["u_prev"], s["k"])
            dm.step(s["x"])
            return dm.last_move

        record("do-mpc / IPOPT (no constraints)", f_dm, "state-space model, exact state; vs ours' gain on the exact free response", exact=True)
    if "python-control" in names and have("control"):
        pc = PyControlMPC(r, constrained=False)
        record("python-control (no constraints)", lambda s: pc.first_move(s["x"], s["u_prev"], s["k"]), pc.how + "; at rest only (35 s a solve)",
               exact=True, only_first=True)
    return out
