"""The closed loop of :mod:`dualarm.sim.closed_loop`, compiled: one numba function runs all samples.

The Python loop (``run_loop(..., engine="python")``) is the reference; this
module does the same arithmetic in the same order, sample for sample, so the
two agree to rounding (the tests compare every recorded array, and the
metrics, to 1e-9).  What it compiles, per sample:

* forward kinematics of both arms, the slave's Levenberg-Marquardt IK
  (:mod:`dualarm.robot._kin_kernels`, replicas of the Robotics Toolbox's
  C++ routines), and both arms' joint servos with their limits;
* the laser (acquisition, range, dropouts, latency, injected frame faults;
  a non-finite frame is dropped) and the master-end estimator (latency
  compensation, the fading-memory tracker); the sensor's random numbers are
  drawn beforehand from the same seeded generator, in the same order as
  :class:`~dualarm.coordination.sensor.LaserSensor` draws them;
* the reference over the horizon and the controller: DMC through the same
  kernel as ``DMC.step`` (:func:`dualarm.control._kernels.dmc_ws_step`), or
  the PID baseline.

QDMC stays on the Python loop: its solvers (the compiled dual active-set
kernel, or daqp for the joint-speed move matrix) are called once a sample
from Python.
Controller step times are taken with ``clock_gettime(CLOCK_MONOTONIC)``
around the controller's part of the sample.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
from pathlib import Path

import numpy as np
from llvmlite import binding as llvm_binding
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from dualarm.control._kernels import HEADER, STEP_NON_FINITE, dmc_ws_step, time_major, workspace_layout
from dualarm.robot._kin_kernels import arm_ik_into, fk_into, jacob0_into

def _drop_stale_cache(cache_dir: str | None) -> None:
    """Delete this module's numba cache when a kernel it calls has changed.

    numba keys a cached function on its own file only, so an edit of
    ``control/_kernels.py`` or ``robot/_kin_kernels.py`` would leave the
    compiled loop running the old copies; a stamp of their sources, kept
    in numba's cache directory for this module (``NUMBA_CACHE_DIR`` or
    ``__pycache__``), catches it.  Runs at import, before any kernel loads.
    """
    here = Path(__file__).resolve()
    deps = (here.parents[1] / "control" / "_kernels.py", here.parents[1] / "robot" / "_kin_kernels.py")
    try:
        digest = hashlib.sha256(b"".join(p.read_bytes() for p in deps)).hexdigest()
        cache = Path(cache_dir) if cache_dir else here.parent / "__pycache__"
        stamp = cache / "_fast_loop.deps"
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for f in cache.glob("_fast_loop.*.nb[ic]"):
            f.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:  # pragma: no cover - a read-only install: numba caches elsewhere
        pass


# the monotonic clock for step times, called from compiled code by name (a ctypes
# pointer would stop numba from caching the kernel): the symbol is registered
# with LLVM's JIT once per process, the call is emitted by an intrinsic
_libc = ctypes.CDLL(None)
llvm_binding.add_symbol("clock_gettime", ctypes.cast(_libc.clock_gettime, ctypes.c_void_p).value)
_CLOCK_MONOTONIC = 1


@intrinsic
def _clock_ns(typingctx):  # pragma: no cover - compiled
    def codegen(context, builder, signature, args):
        i32, i64 = ir.IntType(32), ir.IntType(64)
        ts_t = ir.LiteralStructType([i64, i64])
        fnty = ir.FunctionType(i32, [i32, ts_t.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "clock_gettime")
        ts = cgutils.alloca_once(builder, ts_t)
        builder.call(fn, [ir.Constant(i32, _CLOCK_MONOTONIC), ts])
        sec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 0))
        nsec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 1))
        return builder.add(builder.mul(sec, ir.Constant(i64, 1000000000)), nsec)

    return types.int64(), codegen


#: controller kinds of the kernel
DMC_KIND, PID_KIND = 0, 1
#: kernel status: ok, IK failed (sample in info), controller input not finite (sample and element in info), bad shape
OK, IK_FAILED, BAD_MEASUREMENT, BAD_SHAPE = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def now_ns():  # pragma: no cover - compiled
    """CLOCK_MONOTONIC in ns, from compiled code."""
    return _clock_ns()


@njit(cache=True, nogil=True)
def _mul4(A, B, out):  # pragma: no cover - compiled
    for i in range(4):
        for j in range(4):
            s = 0.0
            for m in range(4):
                s += A[i, m] * B[m, j]
            out[i, j] = s


@njit(cache=True, nogil=True)
def _mul3(A, B, out):  # pragma: no cover - compiled
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += A[i, m] * B[m, j]
            out[i, j] = s


@njit(cache=True, nogil=True)
def _mul3t(A, B, out):  # pragma: no cover - compiled
    """out = A @ B.T"""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += A[i, m] * B[j, m]
            out[i, j] = s


@njit(cache=True, nogil=True)
def exp_so3_into(x, y, z, out):  # pragma: no cover - compiled
    """Rodrigues, the same formulas as :func:`dualarm.coordination.frames.exp_so3` for one vector."""
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-8:
        out[0, 0], out[0, 1], out[0, 2] = 1.0, -z, y
        out[1, 0], out[1, 1], out[1, 2] = z, 1.0, -x
        out[2, 0], out[2, 1], out[2, 2] = -y, x, 1.0
        return
    kx, ky, kz = x / th, y / th, z / th
    s, c = math.sin(th), 1.0 - math.cos(th)
    out[0, 0] = 1.0 - c * (ky * ky + kz * kz)
    out[0, 1] = -s * kz + c * kx * ky
    out[0, 2] = s * ky + c * kx * kz
    out[1, 0] = s * kz + c * kx * ky
    out[1, 1] = 1.0 - c * (kx * kx + kz * kz)
    out[1, 2] = -s * kx + c * ky * kz
    out[2, 0] = -s * ky + c * kx * kz
    out[2, 1] = s * kx + c * ky * kz
    out[2, 2] = 1.0 - c * (kx * kx + ky * ky)


@njit(cache=True, nogil=True)
def log_so3_into(R, out):  # pragma: no cover - compiled
    """Rotation vector of R: the closed form of :func:`dualarm.coordination.frames.log_so3`.

    Within 1e-3 rad of pi (where frames.log_so3 asks scipy) the axis comes
    from the symmetric part instead: agrees with scipy to ~1e-12.
    """
    vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    c = min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) * 0.5))
    th = math.acos(c)
    if th > math.pi - 1e-3:
        # R + R^T = 2 cos(th) I + 2 (1 - cos(th)) k k^T: the largest diagonal gives the best column
        omc = 1.0 - c
        i = 0
        if R[1, 1] > R[i, i]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        kk = math.sqrt(max((R[i, i] - c) / omc, 0.0))
        k0 = kk if i == 0 else (R[0, i] + R[i, 0]) / (2.0 * omc * kk)
        k1 = kk if i == 1 else (R[1, i] + R[i, 1]) / (2.0 * omc * kk)
        k2 = kk if i == 2 else (R[2, i] + R[i, 2]) / (2.0 * omc * kk)
        n = math.sqrt(k0 * k0 + k1 * k1 + k2 * k2)
        k0, k1, k2 = k0 / n, k1 / n, k2 / n
        if k0 * vx + k1 * vy + k2 * vz < 0.0:  # the skew part carries the sign (2 sin(th) k)
            k0, k1, k2 = -k0, -k1, -k2
        # the angle from both parts, accurate near pi
        s = 0.5 * (k0 * vx + k1 * vy + k2 * vz)
        th = math.atan2(s, c)
        out[0], out[1], out[2] = th * k0, th * k1, th * k2
        return
    f = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * math.sin(th))
    out[0], out[1], out[2] = f * vx, f * vy, f * vz


@njit(cache=True, nogil=True)
def servo_step(q, qd, u, phi, gam, vmax, amax, T):  # pragma: no cover - compiled
    """One period of :meth:`dualarm.robot.servo.JointServo.step`, in place on q and qd.

    The limits act joint by joint (a limited joint takes the clipped
    acceleration, the others the exact step), so one pass without
    temporaries does it.
    """
    for i in range(q.shape[0]):
        qn = phi[i, 0, 0] * q[i] + phi[i, 0, 1] * qd[i] + gam[i, 0] * u[i]
        vn = phi[i, 1, 0] * q[i] + phi[i, 1, 1] * qd[i] + gam[i, 1] * u[i]
        acc = (vn - qd[i]) / T
        if abs(acc) > amax[i] or abs(vn) > vmax[i]:
            a = min(max(acc, -amax[i]), amax[i])
            v = min(max(qd[i] + a * T, -vmax[i]), vmax[i])
            qn = q[i] + 0.5 * (qd[i] + v) * T
            vn = v
        q[i] = qn
        qd[i] = vn


@njit(cache=True, nogil=True)
def _first_non_finite(y, ref, fail):  # pragma: no cover - compiled
    """The first NaN or inf of y (ny,), then of ref (P, ny), as the controllers' checks name it.

    Returns True and sets fail[1:5] = [0 (y) or 1 (reference), row, column, value] if there is one.
    """
    for c in range(y.shape[0]):
        if not math.isfinite(y[c]):
            fail[1], fail[2], fail[3], fail[4] = 0.0, c, 0.0, y[c]
            return True
    for i in range(ref.shape[0]):
        for c in range(ref.shape[1]):
            if not math.isfinite(ref[i, c]):
                fail[1], fail[2], fail[3], fail[4] = 1.0, i, c, ref[i, c]
                return True
    return False


@njit(cache=True, nogil=True)
def _to_task(p, T_w_task, out, o):  # pragma: no cover - compiled
    """out[o:o+3] = (p - t) @ R, Cell.world_to_task for one point."""
    d0 = p[0] - T_w_task[0, 3]
    d1 = p[1] - T_w_task[1, 3]
    d2 = p[2] - T_w_task[2, 3]
    for c in range(3):
        out[o + c] = d0 * T_w_task[0, c] + d1 * T_w_task[1, c] + d2 * T_w_task[2, c]


@njit(cache=True, nogil=True)
def run_kernel(  # noqa: PLR0913, PLR0915 - one compiled loop takes everything by argument
    s_consts, s_jtype, s_qlim, m_consts, m_jtype, m_qlim,
    phi, gam, vmax, amax, T,
    q_s0, q_m0, q_ff,
    dist, T_me_st_path, p_me_plan, R_me_plan, R_st_plan, off_plan,
    T_w_task, R0, mount,
    sens_i, sens_f, noise, rot_noise, drop, fault,
    est_i, est_f,
    kind, ws, ws_off, pid_f, pid_state, P, pose,
    reference, actual, predicted, command, master_actual, deviation,
    R_actual, R_desired, q_m_out, q_s_out, q_s_cmd, step_time, snap_free, snap_err, snap_every,
    stats, fail,
):  # pragma: no cover - compiled
    """All samples of the closed loop; see the module docstring and closed_loop.run_loop.

    sens_i = [every, latency_samples], sens_f = [max_range_m, orientation_noise_std_rad];
    est_i = [compensate_latency, use_filter, order], est_f = [filter_hz];
    fault (n, 3): offsets (m) added to the frame acquired at each sample (LaserSensor.set_frame_faults);
    stats receives [acquired, dropped, out_of_range, estimator_updates, controller steps, non_finite];
    fail receives [sample, residual, x, y, z] when IK fails, [sample, 0 (y) or 1 (reference),
    row, column, value] when the controller's input is not finite.  Returns a status.
    """
    n = reference.shape[0]
    K = n - 1
    ny = 6 if pose else 3
    every = sens_i[0]
    lat = sens_i[1]
    max_range = sens_f[0]
    rot_std = sens_f[1]
    compensate = est_i[0] != 0
    use_filter = est_i[1] != 0
    order = est_i[2]
    filter_hz = est_f[0]
    R_task = T_w_task[:3, :3]
    # arm states
    q_s = q_s0.copy()
    qd_s = np.zeros(6)
    q_m = q_m0.copy()
    qd_m = np.zeros(6)
    T_st = np.empty((4, 4))
    T_me = np.empty((4, 4))
    T_des = np.empty((4, 4))
    T_cmd = np.eye(4)
    T_tmp = np.empty((4, 4))
    R_tmp = np.empty((3, 3))
    R_tmp2 = np.empty((3, 3))
    sensor_hist = np.empty((n, 4, 4))
    # sensor: measurements by acquisition sample
    m_valid = np.zeros(n, dtype=np.bool_)
    m_pos = np.empty((n, 3))
    m_rot = np.empty((n, 3, 3))
    acquired = 0
    dropped = 0
    out_of_range = 0
    non_finite = 0
    # estimator
    dev = np.zeros(3)
    rate = np.zeros(3)
    accel = np.zeros(3)
    dev_R = np.eye(3)
    has_filt = False
    f_j = 0
    f_d = np.zeros(3)
    f_v = np.zeros(3)
    f_a = np.zeros(3)
    updates = 0
    # controller
    y = np.empty(ny)
    ref = np.empty((P, ny))
    u = np.empty(ny)
    v3 = np.empty(3)
    q_new = np.empty(6)
    # DMC workspace offsets (dualarm.control._kernels.workspace_layout): a, u, du, free, err; N, nu
    o_a, o_u, o_d, o_f, o_r, N, nu = ws_off[0], ws_off[1], ws_off[2], ws_off[3], ws_off[4], ws_off[5], ws_off[6]
    PN = P * ny
    snap_i = 0
    nsteps = 0  # controller steps taken

    for k in range(n):
        fk_into(s_consts, s_jtype, q_s, T_st)
        fk_into(m_consts, m_jtype, q_m, T_me)
        for c in range(3):
            T_me[c, 3] += dist[k, c]
        # measured output
        _to_task(T_st[:3, 3], T_w_task, y, 0)
        if pose:
            _mul3t(T_st[:3, :3], R0, R_tmp)
            log_so3_into(R_tmp, v3)
            for c in range(3):
                y[3 + c] = R_task[0, c] * v3[0] + R_task[1, c] * v3[1] + R_task[2, c] * v3[2]
        for c in range(3):
            actual[k, c] = y[c]
        q_s_out[k] = q_s
        q_m_out[k] = q_m
        _mul4(T_me, T_me_st_path[k], T_des)
        _to_task(T_des[:3, 3], T_w_task, reference[k], 0)
        R_actual[k] = T_st[:3, :3]
        R_desired[k] = T_des[:3, :3]
        _to_task(T_me[:3, 3], T_w_task, master_actual[k], 0)
        _mul4(T_st, mount, sensor_hist[k])
        # the laser looks at the master's end
        if k % every == 0:
            Ts = sensor_hist[k]
            ai = acquired
            acquired += 1
            for c in range(3):
                v3[c] = T_me[c, 3] - Ts[c, 3]
            r0 = Ts[0, 0] * v3[0] + Ts[1, 0] * v3[1] + Ts[2, 0] * v3[2]
            r1 = Ts[0, 1] * v3[0] + Ts[1, 1] * v3[1] + Ts[2, 1] * v3[2]
            r2 = Ts[0, 2] * v3[0] + Ts[1, 2] * v3[1] + Ts[2, 2] * v3[2]
            if math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) > max_range:
                out_of_range += 1
            elif drop[ai]:
                dropped += 1
            else:
                m_pos[k, 0] = r0 + noise[ai, 0] + fault[k, 0]
                m_pos[k, 1] = r1 + noise[ai, 1] + fault[k, 1]
                m_pos[k, 2] = r2 + noise[ai, 2] + fault[k, 2]
                # R_rel = R_s^T R_me
                for i in range(3):
                    for j in range(3):
                        m_rot[k, i, j] = Ts[0, i] * T_me[0, j] + Ts[1, i] * T_me[1, j] + Ts[2, i] * T_me[2, j]
                if rot_std > 0.0:
                    exp_so3_into(rot_noise[ai, 0], rot_noise[ai, 1], rot_noise[ai, 2], R_tmp)
                    _mul3(R_tmp, m_rot[k], R_tmp2)
                    m_rot[k] = R_tmp2
                # a frame with a NaN or inf is dropped, never delivered (x * 0 is 0 only for a finite x)
                chk = 0.0
                for c in range(3):
                    chk += m_pos[k, c] * 0.0
                    for j in range(3):
                        chk += m_rot[k, c, j] * 0.0
                if chk == 0.0:
                    m_valid[k] = True
                else:
                    non_finite += 1
                    dropped += 1
        # delivered measurement (acquired lat samples ago), estimator update
        ja = k - lat
        if ja >= 0 and m_valid[ja]:
            j = ja if compensate else k
            Ts = sensor_hist[j]
            for c in range(3):
                p = Ts[c, 0] * m_pos[ja, 0] + Ts[c, 1] * m_pos[ja, 1] + Ts[c, 2] * m_pos[ja, 2] + Ts[c, 3]
                v3[c] = p - p_me_plan[j, c]
            if not use_filter:
                for c in range(3):
                    dev[c] = v3[c]
            else:
                if not has_filt:
                    has_filt = True
                    f_j = ja
                    for c in range(3):
                        f_d[c] = v3[c]
                        f_v[c] = 0.0
                        f_a[c] = 0.0
                else:
                    dt = max(ja - f_j, 1) * T
                    th = math.exp(-2.0 * math.pi * filter_hz * dt)
                    for c in range(3):
                        d_pred = f_d[c] + f_v[c] * dt + 0.5 * f_a[c] * dt * dt
                        v_pred = f_v[c] + f_a[c] * dt
                        r = v3[c] - d_pred
                        if order == 1:
                            alpha, beta = 1.0 - th**2, (1.0 - th) ** 2
                            f_d[c] = d_pred + alpha * r
                            f_v[c] = v_pred + (beta / dt) * r
                            f_a[c] = 0.0
                        else:
                            alpha = 1.0 - th**3
                            beta = 1.5 * (1.0 - th) ** 2 * (1.0 + th)
                            gamma = 0.5 * (1.0 - th) ** 3
                            f_d[c] = d_pred + alpha * r
                            f_v[c] = v_pred + (beta / dt) * r
                            f_a[c] = f_a[c] + (2.0 * gamma / dt**2) * r
                    f_j = ja
                tau = (k - f_j) * T
                for c in range(3):
                    dev[c] = f_d[c] + f_v[c] * tau + 0.5 * f_a[c] * tau * tau
                    rate[c] = f_v[c] + f_a[c] * tau
                    accel[c] = f_a[c]
            # orientation deviation: (R_s(j) R_rel) R_me_plan(j)^T
            _mul3(Ts[:3, :3], m_rot[ja], R_tmp)
            _mul3t(R_tmp, R_me_plan[j], dev_R)
            updates += 1
        elif has_filt:
            tau = (k - f_j) * T
            for c in range(3):
                dev[c] = f_d[c] + f_v[c] * tau + 0.5 * f_a[c] * tau * tau
                rate[c] = f_v[c] + f_a[c] * tau
                accel[c] = f_a[c]
        for c in range(3):
            deviation[k, c] = R_task[0, c] * dev[0] + R_task[1, c] * dev[1] + R_task[2, c] * dev[2]
        if k == K:
            command[k] = command[k - 1]
            q_s_cmd[k] = q_s_cmd[k - 1]
            break
        # reference over the horizon: the deviation applied to the master plan, through T_me_st
        for i in range(P):
            kk = k + 1 + i
            h = (i + 1) * T
            for c in range(3):
                dh = dev[c] + rate[c] * h + 0.5 * accel[c] * h * h
                off = off_plan[kk, 0] * dev_R[c, 0] + off_plan[kk, 1] * dev_R[c, 1] + off_plan[kk, 2] * dev_R[c, 2]
                v3[c] = p_me_plan[kk, c] + dh + off
            _to_task(v3, T_w_task, ref[i], 0)
            if pose:
                _mul3(dev_R, R_st_plan[kk], R_tmp)
                _mul3t(R_tmp, R0, R_tmp2)
                log_so3_into(R_tmp2, v3)
                for c in range(3):
                    ref[i, 3 + c] = v3[0] * R_task[0, c] + v3[1] * R_task[1, c] + v3[2] * R_task[2, c]
        t0 = now_ns()
        if kind == DMC_KIND:
            rc = dmc_ws_step(ws, ref, y)  # refuses a NaN or inf before it changes anything
            if rc != 0:
                stats[0], stats[1], stats[2], stats[3], stats[4], stats[5] = acquired, dropped, out_of_range, updates, nsteps, non_finite
                if rc == STEP_NON_FINITE:
                    fail[0] = k
                    _first_non_finite(y, ref, fail)
                    return BAD_MEASUREMENT
                return BAD_SHAPE
            for c in range(ny):
                u[c] = ws[o_u + c]
        else:
            # PID: pid_f = [kp | kiT | alpha | beta | du_max | u_min | u_max | aw] (ny each), anti-windup flag last
            # pid_state = [integral | d | y_prev | u | e | du] (ny each), y_prev valid flag last
            # PID.step's check: all of y and of the reference horizon
            if _first_non_finite(y, ref, fail):
                fail[0] = k
                stats[0], stats[1], stats[2], stats[3], stats[4], stats[5] = acquired, dropped, out_of_range, updates, nsteps, non_finite
                return BAD_MEASUREMENT
            has_prev = pid_state[6 * ny] != 0.0
            for c in range(ny):
                e = ref[0, c] - y[c]
                yp = pid_state[2 * ny + c] if has_prev else y[c]
                i_cand = pid_state[c] + pid_f[ny + c] * e
                d = pid_f[2 * ny + c] * pid_state[ny + c] - pid_f[3 * ny + c] * (y[c] - yp)
                v = pid_f[c] * e + i_cand + d
                u_prev = pid_state[3 * ny + c]
                uc = min(max(v, u_prev - pid_f[4 * ny + c]), u_prev + pid_f[4 * ny + c])
                uc = min(max(uc, pid_f[5 * ny + c]), pid_f[6 * ny + c])
                if pid_f[8 * ny] != 0.0:
                    i_cand = i_cand + pid_f[7 * ny + c] * (uc - v)
                pid_state[c] = i_cand
                pid_state[ny + c] = d
                pid_state[2 * ny + c] = y[c]
                pid_state[3 * ny + c] = uc
                pid_state[4 * ny + c] = e
                pid_state[5 * ny + c] = uc - u_prev
                u[c] = uc
            pid_state[6 * ny] = 1.0
        nsteps += 1
        step_time[k] = (now_ns() - t0) * 1e-9
        for c in range(ny):
            command[k, c] = u[c]
        if kind == DMC_KIND:
            # y(k+1|k) = free(k+1) + a_1 du(k)
            for o in range(ny):
                s = 0.0
                for jj in range(nu):
                    s += ws[o_a + (o * nu + jj) * 2 * N] * ws[o_d + jj]  # a is stored twice over (2N)
                predicted[k + 1, o] = ws[o_f + o * P] + s  # free is output-major
            if k % snap_every == 0:
                for r in range(PN):
                    snap_free[snap_i, r] = ws[o_f + r]
                    snap_err[snap_i, r] = ws[o_r + r]
                snap_i += 1
        # the slave's command: IK of the commanded pose, then both arms' servos
        if pose:
            for c in range(3):
                v3[c] = R_task[c, 0] * u[3] + R_task[c, 1] * u[4] + R_task[c, 2] * u[5]
            exp_so3_into(v3[0], v3[1], v3[2], R_tmp)
            _mul3(R_tmp, R0, R_tmp2)
        else:
            _mul3(dev_R, R_st_plan[k + 1], R_tmp2)
        T_cmd[:3, :3] = R_tmp2
        for c in range(3):
            T_cmd[c, 3] = u[0] * R_task[c, 0] + u[1] * R_task[c, 1] + u[2] * R_task[c, 2] + T_w_task[c, 3]
        ok, res = arm_ik_into(s_consts, s_jtype, s_qlim, T_cmd, q_s, 1e-9, 60, q_new)
        if not ok:
            fail[0] = k + 1
            fail[1] = res
            fail[2] = T_cmd[0, 3]
            fail[3] = T_cmd[1, 3]
            fail[4] = T_cmd[2, 3]
            stats[0], stats[1], stats[2], stats[3], stats[4], stats[5] = acquired, dropped, out_of_range, updates, nsteps, non_finite
            return IK_FAILED
        q_s_cmd[k] = q_new
        servo_step(q_s, qd_s, q_new, phi, gam, vmax, amax, T)
        servo_step(q_m, qd_m, q_ff[k], phi, gam, vmax, amax, T)
    stats[0], stats[1], stats[2], stats[3], stats[4], stats[5] = acquired, dropped, out_of_range, updates, nsteps, non_finite
    return OK


# ------------------------------------------------------------------ Python side
def supports(controller) -> bool:
    """True if the compiled loop can run this controller (DMC on its compiled backend, or PID)."""
    from dualarm.control import DMC, PID, QDMC

    if isinstance(controller, QDMC):
        return False
    if isinstance(controller, DMC):
        return controller._ws is not None
    return isinstance(controller, PID)


def _pid_arrays(pid, ny: int) -> tuple[np.ndarray, np.ndarray]:
    f = np.concatenate(
        [pid.kp, pid._kiT, pid._alpha, pid._beta, pid.du_max, pid.u_min, pid.u_max, pid._aw, [1.0 if pid._anti_windup else 0.0]]
    )
    prev = pid._y_prev
    state = np.concatenate(
        [pid._integral, pid._d, np.zeros(ny) if prev is None else prev, pid._u, pid._e, pid._du, [0.0 if prev is None else 1.0]]
    )
    return np.ascontiguousarray(f, dtype=float), state


def run_compiled(cell, controller, outputs: str, sensor, estimator_cfg, arrays: dict) -> dict:
    """Run every sample in :func:`run_kernel`; fills ``arrays`` (the run's outputs) and returns sensor stats.

    ``controller`` is reset (DMC or PID, see :func:`supports`); ``outputs``
    "position" or "pose"; ``sensor`` the run's fresh, seeded
    :class:`~dualarm.coordination.sensor.LaserSensor` (its random numbers are
    drawn here); ``estimator_cfg`` (compensate_latency, filter_hz or None,
    order); ``arrays`` the preallocated outputs of ``closed_loop.run_loop``
    (m, rad, s), plus ``snapshots`` on return.

    Raises :class:`~dualarm.errors.UnreachableTarget` (the Python loop's
    message: the same sample and target; the residual of a failed search may
    differ in its digits, it is chaotic in the last bits) when the slave's IK fails, :class:`~dualarm.errors.ConfigError`
    for a controller that does not fit the scenario, :class:`~dualarm.errors.MeasurementError` (the
    controller's message) for a NaN or inf in its measurement or reference.
    """
    from dualarm.control import DMC
    from dualarm.errors import ConfigError, MeasurementError, UnreachableTarget
    from dualarm.robot._kin_kernels import kin_table

    K, T = cell.samples, cell.period_s
    P = cell.scenario.dmc.P
    pose = outputs == "pose"
    ny = 6 if pose else 3
    n = K + 1
    s_c, s_j, s_q = kin_table(cell.slave, exact=True)
    m_c, m_j, m_q = kin_table(cell.master, exact=True)
    servo = cell.servo()
    n_acq = K // sensor.every + 1
    noise, rot_noise, drop = sensor.draws(n_acq)
    fault = sensor.frame_fault_offsets(n)
    cfg = sensor.config
    compensate, filter_hz, order = estimator_cfg
    ws_off = np.zeros(7, dtype=np.int64)
    # the Python loop's errors for a controller that does not fit the scenario, before the run
    if isinstance(controller, DMC) and (controller.P != P or controller.ny != ny):
        raise ConfigError(f"must have shape ({controller.P}, {controller.ny}), got ({P}, {ny})", "reference")
    if not isinstance(controller, DMC) and controller.ny != ny:
        raise ConfigError(f"must have {controller.ny} elements, got {ny}", "y_measured")
    if isinstance(controller, DMC):
        kind, ws = DMC_KIND, controller._ws
        lay = workspace_layout(controller.N, controller.ny, controller.nu, P)
        ws_off[:] = [lay["a"].start, lay["u"].start, lay["du"].start, lay["free"].start, lay["err"].start, controller.N, controller.nu]
        pid_f, pid_state = np.zeros(1), np.zeros(1)
    else:
        kind, ws = PID_KIND, np.zeros(HEADER)
        pid_f, pid_state = _pid_arrays(controller, ny)
    snap_every = arrays["snap_every"]
    n_snap = (K - 1) // snap_every + 1
    snap_free = np.zeros((n_snap, P * ny))
    snap_err = np.zeros((n_snap, P * ny))
    stats = np.zeros(6, dtype=np.int64)
    fail = np.zeros(5)
    c = np.ascontiguousarray
    status = run_kernel(
        s_c, s_j, s_q, m_c, m_j, m_q,
        c(servo._phi), c(servo._gam), c(servo.max_velocity), c(servo.max_acceleration), float(T),
        c(cell.q_slave_home, dtype=float), c(cell.q_master_plan[0], dtype=float), c(cell.master_feedforward()),
        c(cell.disturbance_w), c(cell.T_me_st_path), c(cell.master_plan[:, :3, 3]), c(cell.master_plan[:, :3, :3]),
        c(cell.R_slave_tool), c(cell.offset_plan),
        c(cell.T_w_task), c(cell.R_home), c(sensor.mount),
        np.array([sensor.every, sensor.latency_samples], dtype=np.int64),
        np.array([cfg.max_range_m, cfg.orientation_noise_std_rad]),
        noise, rot_noise, drop, fault,
        np.array([1 if compensate else 0, 0 if filter_hz is None else 1, order], dtype=np.int64),
        np.array([0.0 if filter_hz is None else float(filter_hz)]),
        kind, ws, ws_off, pid_f, pid_state, P, pose,
        arrays["reference"], arrays["actual"], arrays["predicted"], arrays["command"], arrays["master_actual"],
        arrays["deviation"], arrays["R_actual"], arrays["R_desired"], arrays["q_m"], arrays["q_s"], arrays["q_s_cmd"],
        arrays["step_time"], snap_free, snap_err, snap_every, stats, fail,
    )
    steps = int(stats[4])
    # the controller's state as the Python loop leaves it, also when the run stops early
    if kind == DMC_KIND:
        controller.k += steps
    else:
        controller._integral = pid_state[:ny].copy()
        controller._d = pid_state[ny : 2 * ny].copy()
        if pid_state[6 * ny] != 0.0:
            controller._y_prev = pid_state[2 * ny : 3 * ny].copy()
        controller._u = pid_state[3 * ny : 4 * ny].copy()
        controller._e = pid_state[4 * ny : 5 * ny].copy()
        controller._du = pid_state[5 * ny : 6 * ny].copy()
        controller.k += steps
    if status == BAD_MEASUREMENT:  # the controller's own refusal (DMC.step, PID.step), in the same words
        arg = "y_measured" if fail[1] == 0.0 else "reference"
        where = f"[{int(fail[2])}]" if fail[1] == 0.0 else f"[{int(fail[2])}, {int(fail[3])}]"
        raise MeasurementError(f"{arg}{where} is {float(fail[4])!r}", arg)
    if status == BAD_SHAPE:  # pragma: no cover - the shapes are checked before the run
        raise ConfigError(f"must have shape ({controller.P}, {controller.ny}), got ({P}, {ny})", "reference")
    snaps = {}
    if kind == DMC_KIND:
        for i in range(n_snap):
            err, free = time_major(snap_err[i], P, ny), time_major(snap_free[i], P, ny)
            snaps[i * snap_every] = (free + controller.A @ (controller.K @ err)).reshape(P, ny)[:, :3].copy()
    arrays["snapshots"] = snaps
    sensor_stats = {"acquired": int(stats[0]), "dropped": int(stats[1]), "non_finite": int(stats[5]), "out_of_range": int(stats[2]),
                    "estimator_updates": int(stats[3])}
    arrays["sensor_stats"] = sensor_stats  # also when the run stops early (below)
    if status == IK_FAILED:
        k = int(fail[0])
        raise UnreachableTarget(
            f"{cell.slave.name}: no IK solution within joint limits for target position "
            f"{np.round(fail[2:5], 4).tolist()} m (residual {fail[1]:.2e}) at sample {k} (t={k * T:.3f} s)",
            k,
            k * T,
        )
    return sensor_stats


@njit(cache=True, nogil=True)
def _det6(A):  # pragma: no cover - compiled
    """Determinant of a 6x6 matrix by Gaussian elimination with partial pivoting (A is overwritten)."""
    n = A.shape[0]
    det = 1.0
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if A[p, c] == 0.0:
            return 0.0
        if p != c:
            for j in range(n):
                A[c, j], A[p, j] = A[p, j], A[c, j]
            det = -det
        det *= A[c, c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for j in range(c, n):
                A[r, j] -= f * A[c, j]
    return det


@njit(cache=True, nogil=True)
def ik_path_kernel(consts, jtype, qlim, poses, q0, check_upto, min_manipulability, out):  # pragma: no cover - compiled
    """IK along a pose path, each sample seeded from the last (``Arm.ik``), with a manipulability floor.

    Returns (status, sample, value): status 0 ok, 1 unreachable at sample,
    2 manipulability ``value`` below the floor at sample (checked up to
    ``check_upto``).
    """
    n = q0.shape[0]
    q = q0.copy()
    qn = np.empty(n)
    J = np.empty((6, n))
    JJ = np.empty((6, 6))
    for k in range(poses.shape[0]):
        ok, _res = arm_ik_into(consts, jtype, qlim, poses[k], q, 1e-9, 60, qn)
        if not ok:
            return 1, k, 0.0
        q[:] = qn
        if k <= check_upto:
            jacob0_into(consts, jtype, q, J)
            for i in range(6):
                for j in range(6):
                    s = 0.0
                    for m in range(n):
                        s += J[i, m] * J[j, m]
                    JJ[i, j] = s
            w = math.sqrt(max(_det6(JJ), 0.0))
            if w < min_manipulability:
                return 2, k, w
        out[k] = q
    return 0, poses.shape[0], 0.0


_drop_stale_cache(getattr(getattr(run_kernel, "_cache", None), "cache_path", None))
