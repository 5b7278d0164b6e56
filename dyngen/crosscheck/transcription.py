"""Transcriptions: how a segment of a motion becomes NLP expressions.

Both cross-check problems (:mod:`.fixed`, :mod:`.free`) describe their motion as a chain of
segments (the phases of a switching structure, or the control intervals of the free
problem). In a segment the right-hand side ``rhs(x, u) -> (xdot, aux)`` has constant
parameters ``u``; the states at the segment boundaries are NLP variables of the problem
and each problem imposes continuity, ``x_boundary[j + 1] = end of segment j``. A
transcription turns one segment into expressions for its end state and its nodes.

:class:`MultipleShootingRK4` is the first transcription. A new one (direct collocation,
another integrator) is a subclass of :class:`AbstractTranscription` plus an entry in
:data:`TRANSCRIPTIONS`; the problems then take it by ``CrosscheckConfig.transcription``.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["Dynamics", "SegmentNodes", "AbstractTranscription", "MultipleShootingRK4",
           "TRANSCRIPTIONS", "make_transcription"]

#: Substep counts up to this are written out as one expression graph (cheap derivatives);
#: more substeps are a CasADi loop (``mapaccum``), compact for large models.
UNROLL_MAX_SUBSTEPS = 4


@dataclass(frozen=True)
class Dynamics:
    """A right-hand side ``rhs(x, u) -> (xdot, aux)``: an SX ``casadi.Function`` with two
    inputs (state x, shape (nx,); parameters u, constant over a segment, shape (nu,)) and
    two outputs (xdot, shape (nx,); aux, shape (naux,), e.g. the holding forces, may be
    empty)."""

    rhs: ca.Function

    @property
    def nx(self) -> int:
        return int(self.rhs.size1_in(0))

    @property
    def nu(self) -> int:
        return int(self.rhs.size1_in(1))

    @property
    def naux(self) -> int:
        return int(self.rhs.size1_out(1))


@dataclass(frozen=True)
class SegmentNodes:
    """One transcribed segment.

    ``end``: the state at the end of the segment (the problem equates it with the next
    boundary state). ``states``: shape (nx, m), the states at the segment's m nodes after
    its start; the last column is ``end``. ``aux``: shape (naux, m), the aux output at the
    nodes from the start up to the last one before the end. ``variables``: decision
    variables the transcription adds (a column, empty for shooting), ``defects``:
    expressions the problem constrains to 0 (empty for shooting).
    """

    end: ca.MX
    states: ca.MX
    aux: ca.MX
    variables: ca.MX = ca.MX(0, 1)
    defects: ca.MX = ca.MX(0, 1)


class AbstractTranscription(abc.ABC):
    """Base class of the transcriptions of a segment (contract for implementers).

    A subclass must

    1. set :attr:`order`, the convergence order of T in the node spacing (the fixed
       problem estimates its error by Richardson extrapolation, |T_2 - T_1| / (2^order - 1));
    2. implement :meth:`segment`: ``(dynamics, x_start, u, h) -> SegmentNodes`` with
       ``x_start`` (nx,) and ``u`` (nu,) CasADi expressions or numbers and ``h`` >= 0 the
       duration (an MX expression). Path constraints are imposed by the problems at
       ``states``/``aux``, so the nodes must cover the segment. Added ``variables`` are
       unbounded and start from :meth:`variables_guess`; ``defects`` must vanish;
    3. implement :meth:`sample`: the same discretization evaluated on numbers, for the
       optimal trajectory; it must agree with :meth:`segment` at the nodes;
    4. implement :meth:`refined` (the same transcription with half the node spacing) and
       :meth:`describe` (a short text of the settings for reports, e.g. "RK4, 40
       substeps"), and set :attr:`name` (the method, e.g. "multiple shooting");
    5. optionally override :meth:`segments`, the ends of P segments at once (the default
       loops over :meth:`segment`), and :meth:`variables_guess`.

    A transcription holds its settings (it may cache the CasADi Functions it builds); it must
    be cheap to create, and the same inputs must give the same expressions.
    """

    order: int = 1
    name: str = ""

    @abc.abstractmethod
    def segment(self, dynamics: Dynamics, x_start: ca.MX, u: ca.MX, h: ca.MX) -> SegmentNodes:
        """Transcribe one segment of duration ``h`` (see the class docstring, point 2)."""

    @abc.abstractmethod
    def sample(self, dynamics: Dynamics, x_start: np.ndarray, u: np.ndarray,
               h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, X, aux) at the nodes of one segment, start included: t shape (m+1,) from 0
        to h, X shape (m+1, nx), aux shape (m+1, naux) (at the end: the aux output there)."""

    @abc.abstractmethod
    def refined(self) -> "AbstractTranscription":
        """The same transcription with half the node spacing."""

    @abc.abstractmethod
    def describe(self) -> str:
        """A short text for reports."""

    def segments(self, dynamics: Dynamics, x_start: ca.MX, u: ca.MX, h: ca.MX) -> SegmentNodes:
        """P segments at once: ``x_start`` (nx, P), ``u`` (nu, P), ``h`` (1, P); returns
        their ends (nx, P) in ``end`` (``states``/``aux`` are left empty)."""
        parts = [self.segment(dynamics, x_start[:, j], u[:, j], h[0, j])
                 for j in range(x_start.shape[1])]
        return SegmentNodes(ca.horzcat(*(p.end for p in parts)), ca.MX(), ca.MX(),
                            ca.vertcat(*(p.variables for p in parts)),
                            ca.vertcat(*(p.defects for p in parts)))

    def variables_guess(self, nodes: SegmentNodes, boundary: np.ndarray) -> np.ndarray:
        """Initial values of ``nodes.variables`` from guessed states at the boundaries of its
        P segments (``boundary`` shape (P+1, nx)): states interpolated linearly inside each
        segment when the count is a multiple of P nx, else zeros."""
        k = nodes.variables.numel()
        P, nx = boundary.shape[0] - 1, boundary.shape[1]
        if k == 0 or k % (P * nx):
            return np.zeros(k)
        s = np.linspace(0.0, 1.0, k // (P * nx) + 2)[1:-1]
        return np.concatenate([(np.outer(1 - s, a) + np.outer(s, b)).ravel()
                               for a, b in zip(boundary[:-1], boundary[1:])])


def rk4_step(rhs: ca.Function, x: ca.SX, u: ca.SX, h: ca.SX) -> tuple[ca.SX, ca.SX]:
    """One classical Runge-Kutta step of x' = rhs(x, u)[0]: (x_next, aux at x)."""
    k1, aux = rhs(x, u)
    k2, _ = rhs(x + h / 2 * k1, u)
    k3, _ = rhs(x + h / 2 * k2, u)
    k4, _ = rhs(x + h * k3, u)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), aux


class MultipleShootingRK4(AbstractTranscription):
    """Direct multiple shooting: each segment is integrated by ``substeps`` fixed RK4
    steps; the nodes are the substep ends (no extra variables, no defects).

    Parameters
    ----------
    substeps : int
        RK4 steps per segment (>= 1).
    unroll : bool, optional
        Write the steps out as one expression graph instead of a CasADi loop; default:
        unrolled up to :data:`UNROLL_MAX_SUBSTEPS` substeps.
    """

    order = 4
    name = "multiple shooting"

    def __init__(self, substeps: int, unroll: bool | None = None) -> None:
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"`substeps` must be an integer >= 1, got {substeps!r}")
        self.substeps = substeps
        self.unroll = substeps <= UNROLL_MAX_SUBSTEPS if unroll is None else bool(unroll)
        self._cache: dict[tuple[int, str], tuple[Dynamics, ca.Function]] = {}

    def __repr__(self) -> str:
        return f"MultipleShootingRK4(substeps={self.substeps})"

    def describe(self) -> str:
        return f"RK4, {self.substeps} substeps"

    def refined(self) -> "MultipleShootingRK4":
        return MultipleShootingRK4(2 * self.substeps)

    def _function(self, dynamics: Dynamics, kind: str) -> ca.Function:
        """The segment Function of ``kind`` ("nodes", "end", "loop"), built once per
        dynamics (every phase of a problem calls the same Function)."""
        key = (id(dynamics), kind)
        if key not in self._cache:
            fn = self._loop(dynamics) if kind == "loop" else self._unrolled(dynamics, kind == "nodes")
            self._cache[key] = (dynamics, fn)  # keeps `dynamics` alive: its id stays unique
        return self._cache[key][1]

    def _unrolled(self, dynamics: Dynamics, nodes: bool) -> ca.Function:
        """seg(x, u, h) -> (states, aux) or (end,) as one SX graph, h the segment duration."""
        x = ca.SX.sym("x", dynamics.nx)
        u = ca.SX.sym("u", dynamics.nu)
        h = ca.SX.sym("h")
        hs = h / self.substeps
        xs, auxs = [], []
        xk = x
        for _ in range(self.substeps):
            xk, aux = rk4_step(dynamics.rhs, xk, u, hs)
            xs.append(xk)
            auxs.append(aux)
        out = [ca.horzcat(*xs), ca.horzcat(*auxs)] if nodes else [xk]
        return ca.Function("rk4_segment", [x, u, h], out)

    def _loop(self, dynamics: Dynamics) -> ca.Function:
        """step(x, h, u) -> (x_next, aux) mapped ``substeps`` times, accumulating x."""
        x = ca.SX.sym("x", dynamics.nx)
        u = ca.SX.sym("u", dynamics.nu)
        h = ca.SX.sym("h")
        x_next, aux = rk4_step(dynamics.rhs, x, u, h)
        step = ca.Function("rk4_step", [x, h, u], [x_next, aux])
        return step.mapaccum("rk4_segment", self.substeps)

    def _nodes(self, dynamics: Dynamics, x_start, u, h):
        K = self.substeps
        if self.unroll:
            return self._function(dynamics, "nodes")(x_start, u, h)
        return self._function(dynamics, "loop")(x_start, ca.repmat(h / K, 1, K), ca.repmat(u, 1, K))

    def segment(self, dynamics: Dynamics, x_start: ca.MX, u: ca.MX, h: ca.MX) -> SegmentNodes:
        states, aux = self._nodes(dynamics, x_start, u, h)
        return SegmentNodes(states[:, self.substeps - 1], states, aux)

    def segments(self, dynamics: Dynamics, x_start: ca.MX, u: ca.MX, h: ca.MX) -> SegmentNodes:
        P = x_start.shape[1]
        if self.unroll:
            ends = self._function(dynamics, "end").map(P)(x_start, u, h)
            return SegmentNodes(ends, ca.MX(), ca.MX())
        return super().segments(dynamics, x_start, u, h)

    def sample(self, dynamics: Dynamics, x_start: np.ndarray, u: np.ndarray,
               h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        states, aux = (np.asarray(a) for a in self._nodes(dynamics, np.asarray(x_start, float),
                                                          np.asarray(u, float), float(h)))
        _, aux_end = dynamics.rhs(states[:, -1], u)
        X = np.column_stack([x_start, states]).T
        A = np.column_stack([aux, np.asarray(aux_end)]).T
        return np.linspace(0.0, h, self.substeps + 1), X, A


#: Transcriptions by name (``CrosscheckConfig.transcription``): name -> factory(substeps).
TRANSCRIPTIONS: dict[str, type[AbstractTranscription]] = {
    "multiple-shooting-rk4": MultipleShootingRK4,
}


def make_transcription(name: str, substeps: int) -> AbstractTranscription:
    """The transcription ``name`` of :data:`TRANSCRIPTIONS` with ``substeps`` nodes per
    segment."""
    return TRANSCRIPTIONS[name](substeps)
