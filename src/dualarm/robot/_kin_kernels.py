"""Compiled (numba) copy of the arm kinematics that :class:`~dualarm.robot.arm.Arm` gets from the toolbox.

The functions here reproduce, operation for operation, the Robotics Toolbox's
C++ kernels behind ``Arm.fk`` / ``Arm.jacobian`` / ``Arm.ik``
(``_c_ETS_fkine``, ``_c_ETS_jacob0`` and
``_c_IK_LM_c(fknm, T, q0, ilimit, 1, tol, True, None, lam, "chan")``), so
that a whole closed-loop simulation can run inside one ``@njit`` function.
Every kernel is ``@njit(cache=True, nogil=True)``, takes float64 C-contiguous
arrays (other layouts work but compile another specialisation) and can be
called from other njit code.  No fastmath: it would change the rounding.

Kinematic table (built once, in Python, by :func:`kin_table`)
-------------------------------------------------------------
``consts`` (K+1, 4, 4), ``jtype`` (K,) int64, ``qlim`` (2, n)::

    T(q) = consts[0] @ E(jtype[0], .) @ consts[1] @ ... @ E(jtype[K-1], .) @ consts[K]

``jtype`` codes: 0 Rx, 1 Ry, 2 Rz, 3 tx, 4 ty, 5 tz, plus 8 if the joint is
flipped (its variable negated); the joints take q[0], q[1], ... in order.
The default table merges each run of constant elements into one matrix, so
K = n.  ``kin_table(arm, exact=True)`` keeps every constant element of the
toolbox's sequence on its own (code -1 = "no joint after this constant"),
K >= n (9 to 16 for the arms tested): the kernels then perform exactly the
floating-point operations of the toolbox's C++ and agree with it bit for bit
(FK, Jacobian, every IK iterate, residual, iteration count).  With merged
constants the products are associated differently: FK and Jacobian move by up
to ~4e-16, and IK makes the same decisions (success, iteration count, in all
cases measured) but lands on a q that differs by typically < 1e-12, up to 2e-11
after long searches, and its residual (E at convergence, i.e. rounding noise)
differs completely.  Use ``exact=True`` to
reproduce the toolbox; the kernels take n from q / out / qlim, never from
the table's length, and check that they fit.

Floating-point order
--------------------
The toolbox (Eigen 3.4, built for SSE2 without FMA) does not sum in textbook
order everywhere; the orders below were read from Eigen's sources and checked
against the toolbox's compiled module:

* 4x4 products: ((a0 b0 + a1 b1) + a2 b2) + a3 b3, structural zeros dropped
  (adding an exact zero does not change a sum).
* angle-axis error: rows 0, 1 of Tep.R @ Te.R^T sequential, row 2 as
  a0 + (a1 + a2); trace as R00 + (R11 + R22); |li| as sqrt((l0^2 + l1^2) + l2^2);
  below |li| 1e-6 Eigen's AngleAxisd(Quaternion(R)), including stableNorm.
* E = 0.5 e'We e (We = I) as (x0 + (x2 + x4)) + (x1 + (x3 + x5)).
* the Chan step (J'J + lam E I)^-1 J'e: J'e and J'J sequential over the 6
  rows of J, the inverse from Eigen's unblocked partial-pivot LU followed by
  its blocked triangular solves of the identity (panels of 4, multiplication by
  the reciprocal of the pivots in the upper solve), then the inverse times J'e.

Bit-for-bit agreement is verified for 6-joint arms (the only ones ``Arm``
builds); other n are computed the same way but are not checked.

IK semantics copied from the C++ (where it differs from the Python ``IK_LM``,
which also inverts with LAPACK, evaluates E after every step and returns the
last iterate on failure)
-----------------------------------------------------------------------------
* the iteration counter starts at 1 and counts evaluations: an already
  converged seed returns 1 iteration; a search that runs out returns
  ``ilimit + 1`` (the ``ilimit``-th step is taken but never evaluated);
* the residual returned is the E of the last evaluation;
* on convergence revolute joints outside their limits are moved by whole
  turns (``_normalise_q``), then the limits are checked;
* on failure (iteration limit or a solution outside the limits) the C++ draws
  a fresh random configuration before giving up and returns *that* as q: we do
  the same with the same generator (the C library's ``rand()``, through Eigen's
  ``VectorXd::Random`` formula), so ``out_q`` matches the toolbox even then
  (given the same ``srand`` state) and is meaningless in both.

The kernels live by concept in :mod:`dualarm.robot._kin_tables` (the
table, built in Python), :mod:`dualarm.robot._kin_fk` (FK and Jacobian) and
:mod:`dualarm.robot._kin_ik` (the LM IK); this module re-exports them.
"""

from __future__ import annotations

from dualarm.robot._kin_fk import (  # noqa: F401 - re-exported: the module's names before the split
    _copy44,
    _lmul_const,
    _lmul_joint,
    _mul_const_right,
    _mul_joint_right,
    _n_joints,
    fk_into,
    jacob0_into,
)
from dualarm.robot._kin_ik import (  # noqa: F401 - re-exported: the module's names before the split
    _EPS,
    _HIGHEST,
    _PI,
    _PI_X2,
    _RAND_MAX,
    _c_pow,
    _c_rand,
    _chan_step,
    _cpp_round,
    _half_sq_err,
    _normalise_and_check,
    _rand_q,
    angle_axis_into,
    arm_ik_from_into,
    arm_ik_into,
    ik_lm_chan,
)
from dualarm.robot._kin_tables import FLIP, JOINT_CODES, NO_JOINT, _merge, kin_table  # noqa: F401 - re-exported

__all__ = [
    "fk_into",
    "jacob0_into",
    "angle_axis_into",
    "ik_lm_chan",
    "arm_ik_into",
    "arm_ik_from_into",
    "kin_table",
    "JOINT_CODES",
    "FLIP",
    "NO_JOINT",
]
