"""Reports: JSON documents, text tables, CSV and figures of simulations and syntheses.

JSON and text number joints from 1, as the paper does. matplotlib is imported lazily and
used with the Agg backend; every axis is labelled with its unit.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .simulate import SimulationResult


def _unit(model, i: int) -> tuple[str, str]:
    """(coordinate unit, force unit) of joint i: rad and N m for revolute joints, m and N for
    prismatic ones, "rad or m" when the model does not say (``[model].joints``)."""
    kinds = model.joint_kinds
    if kinds is None:
        return "rad or m", "N m or N"
    return ("m", "N") if kinds[i] == "prismatic" else ("rad", "N m")


def simulation_json(result: SimulationResult, model) -> dict:
    """The ``simulate`` keys of docs/DESIGN.md section 3."""
    return {
        "status": result.status.name.lower(),
        "message": result.message,
        "T": result.T,
        "final": result.final,
        "events": [{"joint": e.joint + 1, "kind": e.kind, "t": e.t, "q": e.q, "qdot": e.qdot}
                   for e in result.events],
        "holding": {"max_abs": result.holding_max, "within_bounds": bool(result.holding_within_bounds)},
        "stats": {"steps": result.steps, "rejected": result.rejected, "nfev": result.nfev},
    }


def shooting_json(res, model) -> dict:
    """The ``shoot`` keys: the simulate keys plus switch, iterations, simulations, residual."""
    doc = simulation_json(res.simulation, model) if res.simulation is not None else {}
    doc["simulation_status"] = doc.pop("status", None)
    doc.update({
        "status": res.status.name.lower() if (res.simulation is None or res.simulation.success or not res.success)
        else res.simulation.status.name.lower(),
        "message": res.message,
        "method": res.method,
        "order": [k + 1 for k in res.order],
        "start": list(res.start_values),
        "switch": res.switch_values,
        "final": res.final,
        "T": res.T,
        "iterations": res.iterations,
        "simulations": res.simulations,
        "residual": res.residual,
        "seconds": res.seconds,
    })
    return doc


def order_json(o) -> dict:
    return {"order": [k + 1 for k in o.order], "start": list(o.start_values),
            "switch": o.switch_values, "final": o.final, "T": o.T, "status": o.status.label,
            "message": o.message, "certificate": o.certificate, "shoots": o.shoots,
            "simulations": o.simulations, "seconds": o.seconds}


def synthesis_json(result) -> dict:
    return {"best": order_json(result.best) if result.best else None,
            "orders": [order_json(o) for o in result.orders],
            "simulations": result.simulations, "seconds": result.seconds}


def fmt(values, digits: int = 4) -> str:
    if values is None:
        return "-"
    return "(" + ", ".join(f"{v:.{digits}f}" for v in np.atleast_1d(values)) + ")"


def print_simulation(result: SimulationResult, model) -> None:
    names = model.coordinates
    print(f"status: {result.status.name.lower()} ({result.message})")
    print(f"{'joint':>5} {'event':>6} {'t [s]':>10}   q, qdot")
    for e in result.events:
        print(f"{e.joint + 1:>5} {e.kind:>6} {e.t:>10.6f}   q = {fmt(e.q)}, qdot = {fmt(e.qdot)}")
    print(f"F = {fmt(result.final, 6)}   T = {result.T:.6f} s")
    within = "within bounds" if result.holding_within_bounds else "OUTSIDE the bounds"
    print("largest holding force: " + ", ".join(
        f"{names[i]} {v:.4g} {_unit(model, i)[1]}" for i, v in enumerate(result.holding_max)) + f" ({within})")
    print(f"integrator: {result.steps} steps ({result.rejected} rejected), {result.nfev} RHS evaluations")


def print_order_table(result, model) -> None:
    print(f"{'order':>10} {'start p':>18} {'switch q^s':>26} {'F':>26} {'T [s]':>10}  status")
    for o in result.orders:
        order = "(" + ",".join(str(k + 1) for k in o.order) + ")"
        T = f"{o.T:.6f}" if np.isfinite(o.T) else "-"
        print(f"{order:>10} {fmt(o.start_values):>18} {fmt(o.switch_values):>26} {fmt(o.final):>26} {T:>10}  {o.status}")
    for o in result.orders:
        if not o.success:
            print(f"  order ({','.join(str(k + 1) for k in o.order)}): {o.message}")
    if result.best is None:
        print("no P-control exists for this task (every order is infeasible)")
        return
    b = result.best
    print(f"P0-control: order ({','.join(str(k + 1) for k in b.order)}), start {fmt(b.start_values)}, "
          f"switch {fmt(b.switch_values)}, T = {b.T:.4f} s")
    print(f"  certified by: {b.certificate}")
    print(f"  {result.simulations} simulations in {result.seconds * 1e3:.1f} ms")


def write_orders_csv(result, path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["order", "start", "switch", "final", "T", "status"])
        for o in result.orders:
            w.writerow([" ".join(str(k + 1) for k in o.order), " ".join(f"{v:.12g}" for v in o.start_values),
                        " ".join(f"{v:.12g}" for v in (o.switch_values if o.switch_values is not None else [])),
                        " ".join(f"{v:.12g}" for v in (o.final if o.final is not None else [])),
                        f"{o.T:.12g}", o.status])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path) -> Path:
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_motion(result: SimulationResult, model, path: Path, title: str = "") -> Path:
    """q(t), qdot(t) and R(t) of every joint with the events marked (cf. the paper's Figs. 4-6)."""
    plt = _pyplot()
    traj = result.trajectory
    n = model.n
    fig, axes = plt.subplots(3, n, figsize=(4.2 * n, 8), sharex=True, squeeze=False)
    markers = {"start": "o", "switch": "s", "stop": "x"}
    for i in range(n):
        qu, fu = _unit(model, i)
        name = model.coordinates[i]
        for row, (data, label) in enumerate(((traj.q[:, i], f"{name} [{qu}]"),
                                             (traj.qdot[:, i], f"{name}_dot [{qu}/s]"),
                                             (traj.R[:, i], f"R{i + 1} [{fu}]"))):
            ax = axes[row, i]
            ax.plot(traj.t, data, lw=1.4)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            for e in result.events:
                if e.joint == i:
                    if row == 2:  # R jumps at events: mark the time only
                        ax.axvline(e.t, color="C3", ls=":", lw=1)
                    else:
                        ax.plot(e.t, e.q[i] if row == 0 else e.qdot[i], markers[e.kind], color="C3", ms=6,
                                label=e.kind)
            if row == 0:
                ax.set_title(f"joint {i + 1}")
        axes[2, i].set_xlabel("t [s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        axes[0, 0].legend(dict(zip(labels, handles)).values(), dict(zip(labels, handles)).keys(), fontsize=8)
    fig.suptitle(title or f"{model.name}: T = {result.T:.4f} s")
    return _save(plt, fig, path)


def plot_start_scan(result, model, path: Path) -> Path:
    """T against the start value for each order (the first start value of each order);
    start values without a valid P-control are ticked along the bottom."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    infeasible_label = "no valid P-control (e.g. holding force out of bounds)"
    labelled = False
    for k, o in enumerate(result.orders):
        pts = sorted((key[0], T) for key, T in o.scan if key)
        if not pts:
            continue
        unit = _unit(model, o.order[0])[0]
        label = "order (" + ",".join(str(j + 1) for j in o.order) + f"), p in {model.coordinates[o.order[0]]} [{unit}]"
        good = [(p, T) for p, T in pts if np.isfinite(T)]
        if good:
            ax.plot([p for p, _ in good], [T for _, T in good], ".-", color=f"C{k}", label=label)
        bad = [p for p, T in pts if not np.isfinite(T)]
        if bad:
            ax.plot(bad, np.zeros(len(bad)), "|", color=f"C{k}", ms=10, transform=ax.get_xaxis_transform(),
                    label=None if labelled else infeasible_label)
            labelled = True
        if o.success:
            ax.plot(o.start_values[0], o.T, "*", ms=12, color="C3")
    ax.set_xlabel("start value p [rad or m: coordinate of the first joint of the order]")
    ax.set_ylabel("T [s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{model.name}: minimum time against start value (star: best per order)")
    return _save(plt, fig, path)


def sample(sim, control, T: float, count: int = 400) -> SimulationResult:
    """Re-run ``control`` with its trajectory sampled on ``count`` points of [0, T]."""
    return sim.run(control, sample_times=np.linspace(0.0, T, count))


def plot_closedloop(rep, predicted: SimulationResult, model, path: Path) -> Path:
    """q(t) and R(t) of the closed-loop runs (threshold, time-scheduled) over the open-loop
    prediction ``predicted`` (a sampled simulation of the same control)."""
    plt = _pyplot()
    n = model.n
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 5.6), sharex=True, squeeze=False)
    traj = predicted.trajectory
    for i in range(n):
        qu, fu = _unit(model, i)
        for row, (pred, label) in enumerate(((traj.q[:, i], f"{model.coordinates[i]} [{qu}]"),
                                             (traj.R[:, i], f"R{i + 1} [{fu}]"))):
            ax = axes[row, i]
            ax.plot(traj.t, pred, color="0.6", lw=3, label="prediction (open loop)")
            for run, style in ((rep.threshold, "-"), (rep.time_scheduled, "--")):
                data = run.q[:, i] if row == 0 else run.R[:, i]
                ax.plot(run.t, data, style, lw=1.2, label=run.policy.replace("_", "-"))
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0, i].set_title(f"joint {i + 1}")
        axes[1, i].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8)
    pert = ", ".join(f"{k} {100 * (v - 1):+g}%" for k, v in rep.perturbation.items()) or "nominal plant"
    fig.suptitle(f"{model.name}: closed loop at {rep.period:g} s ({pert}); predicted T = {rep.spec.T:.4f} s")
    return _save(plt, fig, path)
