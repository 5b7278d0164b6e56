"""Valid lower bounds on the time T of every P-control of an order (pruning of orders).

A joint i is *decoupled* when its acceleration in the held dynamics depends on its own
state, force and mode only: qddot_i = f_i(q_i, qdot_i, R_i, moving_i), structurally (the
CasADi expression of ``held_dynamics`` does not depend on any other joint's q, qdot, R or
mode; the test is conservative: a dependence that cancels numerically still counts). Then
joint i's motion from its start is the same in every P-control: regime I, regime II, stop,
with the one switching value that brings it to rest at q_i^f (its own 1-DOF shooting
equation). Its duration d_i is fixed, it starts at tau_i >= 0 and T >= t_i^f = tau_i + d_i
>= d_i, whatever the order and the start values.

:func:`order_lower_bound` returns max_i d_i over the decoupled moving joints (minus a margin
for the shooting and integration tolerances), or 0 without a decoupled joint. The bound
is the same for every order: once the best T found reaches it, no remaining order can be
strictly faster and the search over orders can stop (docs/DESIGN.md section 6).

Joint indices are 0-based here.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from .shoot import ShootConfig, shoot
from .simulate import Simulator

BOUND_RTOL = 1e-8  # relative margin subtracted from d_i: its value in another P-control differs by
#                    the shooting tolerance (1e-10 on F) and the integrator's (rtol 1e-10), ~1e-10 relative
BOUND_ATOL = 1e-12  # absolute margin (s)
PRUNE_RTOL = 2e-8  # an order is pruned when it cannot beat the best T by more than this (relative)


@dataclass(frozen=True)
class OrderBound:
    """A lower bound on T (s) of every P-control of ``order``.

    ``value``: T >= value for every feasible P-control of the order (0 if nothing is
    known); ``solo_times``: (joint, d_i in s) of the decoupled moving joints used;
    ``reason``: why the bound holds, in one line.
    """

    order: tuple[int, ...]
    value: float
    solo_times: tuple[tuple[int, float], ...]
    reason: str

    def prunes(self, best_T: float, rtol: float = PRUNE_RTOL) -> bool:
        """True when no P-control of the order can be faster than ``best_T`` (s) by more
        than ``rtol * best_T`` (the noise level of T itself; it must exceed BOUND_RTOL, or
        the order that attains the bound could never prune the others)."""
        return self.value >= best_T * (1.0 - rtol)


def decoupled_joints(compiled) -> tuple[int, ...]:
    """Joints (0-based) whose held-dynamics acceleration depends on their own q, qdot, R and
    mode only (structural test on the CasADi expression; conservative)."""
    f = compiled.functions.held_dynamics
    n = compiled.model.n
    q, qd, R, mv = (ca.SX.sym(name, n) for name in ("q", "qd", "R", "mv"))
    try:
        if not f.is_a("SXFunction"):
            f = f.expand()
        qdd = f(q, qd, R, mv)[0]
    except (RuntimeError, NotImplementedError):
        return ()
    out = []
    for i in range(n):
        others = [v[j] for j in range(n) if j != i for v in (q, qd, R, mv)]
        if not others or not ca.depends_on(qdd[i], ca.vertcat(*others)):
            out.append(i)
    return tuple(out)


def solo_time(compiled, joint: int, *, config: ShootConfig = ShootConfig()) -> float | None:
    """d_i (s): the rest-to-rest time of a decoupled joint alone (the others held at q^0),
    by shooting its one switching value; None if no such motion is found."""
    model = compiled.model
    target = list(model.task.start)
    target[joint] = model.task.target[joint]
    alone = replace(compiled, model=replace(model, task=replace(model.task, target=tuple(target))))
    res = shoot(alone, (joint,), (), config=config, simulator=Simulator(alone, config.simulate),
                full_result=False)
    return float(res.T) if res.feasible else None


def decoupled_solo_times(compiled, *, config: ShootConfig = ShootConfig()) -> tuple[tuple[int, float], ...]:
    """(joint, d_i in s) of every decoupled moving joint whose solo motion exists: the data
    of :func:`order_lower_bound`, to compute once and pass for many orders."""
    model = compiled.model
    moving = np.flatnonzero(np.asarray(model.task.target) != np.asarray(model.task.start))
    out = []
    for i in decoupled_joints(compiled):
        if i in moving:
            d = solo_time(compiled, i, config=config)
            if d is not None:
                out.append((i, d))
    return tuple(out)


def order_lower_bound(compiled, order, *, config: ShootConfig = ShootConfig(),
                      solo_times: tuple[tuple[int, float], ...] | None = None) -> OrderBound:
    """A valid lower bound on T of every P-control of ``order`` (module docstring).

    Parameters
    ----------
    compiled : CompiledModel
    order : sequence of int
        0-based start order of the moving joints.
    config : ShootConfig
        Shooting and integrator settings of the solo solves.
    solo_times : tuple, optional
        :func:`decoupled_solo_times` of the model, computed once for many orders.

    Returns
    -------
    OrderBound
        ``value`` = max_i d_i (1 - BOUND_RTOL) - BOUND_ATOL over the decoupled moving
        joints, 0 without one. The value is the same for every order.
    """
    order = tuple(int(k) for k in order)
    moving = set(int(i) for i in np.flatnonzero(np.asarray(compiled.model.task.target)
                                                != np.asarray(compiled.model.task.start)))
    if set(order) != moving or len(order) != len(moving):
        raise ValueError(f"`order` {tuple(k + 1 for k in order)} must be a permutation of the moving "
                         f"joints {tuple(k + 1 for k in sorted(moving))} (joints numbered from 1)")
    solo = decoupled_solo_times(compiled, config=config) if solo_times is None else tuple(solo_times)
    if not solo:
        return OrderBound(order, 0.0, (), "no decoupled moving joint: no bound beyond T >= 0")
    joint, d = max(solo, key=lambda item: item[1])
    value = max(d * (1.0 - BOUND_RTOL) - BOUND_ATOL, 0.0)
    return OrderBound(order, value, tuple(solo),
                      f"joint {joint + 1} is decoupled: its motion takes d = {d:.6f} s in every P-control "
                      f"and it starts at t >= 0, so T >= d")
