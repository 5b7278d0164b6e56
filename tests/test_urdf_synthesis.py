"""P0 synthesis on a URDF robot, replayed independently: the UR5 with its wrist locked moves
shoulder pan, shoulder lift and elbow by 0.5, 0.4 and -0.3 rad under gravity with the URDF's
effort limits (150 N m). The optimum's P-control is integrated again with Pinocchio's
dynamics (crba/rnea for the holding forces of held joints, ``pinocchio.aba`` for the
accelerations) in scipy's DOP853 with events; T and F agree to 1e-8."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

pin = pytest.importorskip("pinocchio")

from test_urdf_pinocchio import ROBOTS, needs_robots, pinocchio_model  # noqa: E402

LOCK = ["wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
START, TARGET = [0.0, -1.0, 1.0], [0.5, -0.6, 0.7]
TOL = 1e-8
EVENT_RESOLUTION = 1e-9  # s


class PControlReplay:
    """Paper section 2 on Pinocchio's dynamics: joints start in ``order`` (joint order[i+1]
    when q[order[i]] reaches p[i], or when order[i] stops first), push with the bound in
    their direction of motion until q_i reaches q^s_i, then with the opposite bound until
    qdot_i = 0; held joints have qddot = 0."""

    def __init__(self, model, upper, lower, q0, qf):
        self.model, self.data = model, model.createData()
        self.upper, self.lower = np.asarray(upper), np.asarray(lower)
        self.q0, self.sign = np.asarray(q0, float), np.sign(np.asarray(qf) - np.asarray(q0))
        self.n = len(q0)

    def accelerations(self, q, v, moving, regime):
        """qddot from pinocchio.aba with the relay forces on moving joints and the holding
        forces (from crba and rnea) on held ones."""
        push = np.where(self.sign > 0, self.upper, self.lower)
        brake = np.where(self.sign > 0, self.lower, self.upper)
        R = np.where(regime == 1, push, brake)
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        N = pin.rnea(self.model, self.data, q, v, np.zeros(self.n))
        m = moving
        tau = np.array(N)  # held joints at rest: tau_h = M_hm qdd_m + N_h
        if m.any():
            qdd_m = np.linalg.solve(M[np.ix_(m, m)], R[m] - N[m])
            tau[~m] = M[np.ix_(~m, m)] @ qdd_m + N[~m]
            tau[m] = R[m]
        qdd = pin.aba(self.model, self.data, q, v, tau)
        return np.where(m, qdd, 0.0), tau

    def run(self, order, p, qs, t_max=5.0):
        n, order = self.n, list(order)
        qs = np.asarray(qs, float)
        x = np.concatenate([self.q0, np.zeros(n)])
        t = 0.0
        moving, regime = np.zeros(n, bool), np.ones(n, int)
        stopped, t_stop = np.zeros(n, bool), np.full(n, np.nan)
        next_start = 0  # index into order of the next joint to start
        holding = np.zeros(n)

        def start_next():
            nonlocal next_start
            while next_start < n:
                j = order[next_start]
                moving[j] = True
                next_start += 1
                prev = j
                if next_start < n and np.isclose(p[next_start - 1], x[prev], rtol=0, atol=0):
                    continue  # a start value at q^0 of the previous joint: simultaneous start
                break

        start_next()
        while not stopped.all():
            events, labels = [], []
            for j in np.flatnonzero(moving):
                if regime[j] == 1:
                    events.append(self._event(lambda t, y, j=j: y[j] - qs[j], self.sign[j]))
                    labels.append(("switch", j))
                else:
                    events.append(self._event(lambda t, y, j=j: y[n + j], -self.sign[j]))
                    labels.append(("stop", j))
            if next_start < n:
                prev, value = order[next_start - 1], p[next_start - 1]
                events.append(self._event(lambda t, y, prev=prev, value=value: y[prev] - value, self.sign[prev]))
                labels.append(("start", order[next_start]))

            def rhs(t, y):
                qdd, _ = self.accelerations(y[:n], y[n:], moving, regime)
                return np.concatenate([y[n:], qdd])

            sol = solve_ivp(rhs, (t, t_max), x, method="DOP853", rtol=1e-13, atol=1e-13, events=events,
                            dense_output=True)
            hits = [(te[0], k) for k, te in enumerate(sol.t_events) if len(te)]
            assert hits, "no event before t_max"
            t_event, k = min(hits)
            # Holding forces along the phase. A phase shorter than EVENT_RESOLUTION lies between
            # near-simultaneous events (joints of an equal-finish optimum stopping within
            # 1e-11 s): which of them stops first is below both integrators' resolution, so
            # neither order can be checked against the other there.
            for ts in np.linspace(t, t_event, 41) if t_event - t > EVENT_RESOLUTION else ():
                y = sol.sol(ts) if ts < t_event else sol.y_events[k][0]
                _, tau = self.accelerations(y[:n], y[n:], moving, regime)
                holding = np.maximum(holding, np.where(moving, 0.0, np.abs(tau)))
            t = t_event
            x = sol.y_events[k][0].copy()
            kind, j = labels[k]
            if kind == "switch":
                regime[j] = 2
            elif kind == "stop":
                x[n + j] = 0.0
                moving[j], stopped[j], t_stop[j] = False, True, t
                if next_start < n and order[next_start - 1] == j:
                    start_next()  # the previous joint stopped before reaching the start value
            else:
                start_next()
        return float(np.nanmax(t_stop)), x[:n].copy(), holding

    @staticmethod
    def _event(fun, direction):
        fun.terminal, fun.direction = True, float(direction)
        return fun


@needs_robots
def test_ur5_subchain_p0_replayed_with_pinocchio(tmp_path):
    from dyngen.build import build_model
    from dyngen.model import load_model
    from dyngen.synthesize import synthesize

    path = ROBOTS / "ur_description/urdf/ur5_robot.urdf"
    toml = tmp_path / "ur5_arm.toml"
    toml.write_text(f'[model]\nname = "ur5_arm"\n[urdf]\nfile = "{path}"\nlock = {LOCK!r}\n'
                    f"[task]\nstart = {START}\ntarget = {TARGET}\n".replace("'", '"'))
    model = load_model(toml)
    assert model.coordinates == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint")
    assert model.bounds.upper == (150.0, 150.0, 150.0)  # the URDF effort limits
    result = synthesize(build_model(model))
    best = result.best
    assert best is not None and best.success, [(o.order, o.status, o.message) for o in result.orders]
    replay = PControlReplay(pinocchio_model(path, LOCK), model.bounds.upper, model.bounds.lower, START, TARGET)
    T, F, holding = replay.run(best.order, best.start_values, best.switch_values)
    assert abs(T - best.T) < TOL, (T, best.T)
    assert np.max(np.abs(F - best.final)) < TOL, (F, best.final)
    assert np.all(holding <= 150.0 * (1 + 1e-9)), holding  # held joints stay within their bounds
