"""The radio between the vehicles (docs/design.md "The radio"): what a vehicle knows of
each neighbour is the last message that arrived from it.

Every vehicle broadcasts its own sensed state [x, y, vx, vy] every ``every`` control steps.
Each directed link (receiver i, sender j) decides per message, from pre-drawn uniforms:

* loss: lost when u < 1 - (1 - loss)(1 - q_GE)(1 - q_range), with q_GE the Gilbert-Elliott
  state's loss (the state moves first, good -> bad with p_good_bad, bad -> good with
  p_bad_good) and q_range = (d_ij / comm_range_j)^exponent (1 beyond comm_range). One
  uniform per message decides, so a higher loss loses a superset of the messages of a
  lower one under the same seed (common random numbers);
* latency: delay_s plus the jitter (uniform in [0, width] or |N(0, sigma)|, capped at
  5 sigma), rounded up to whole control steps; without ``reorder`` a message never arrives
  before one sent earlier on the same link.

The receiver's estimate of j is the last arrived state propagated with its velocity for
min(age, horizon_s), age the time since that state was sent; beyond the horizon it is
held (stale). A link silent for longer than timeout_s is reported once: the runtime turns
it into the ``link_down`` of the topology (executor/level2/faults.py), the same handling as
a scripted fault. The link then stays down for the rest of the mission.

At t = 0 every vehicle knows every other's initial state (the formation is assembled with
everyone heard).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["Channel", "channel_step", "DRAW_BLOCK"]

#: Control steps of channel draws made at a time.
DRAW_BLOCK = 256
#: Seed-stream tag of the channel's draws (mixed with the run's seed).
_CHANNEL_STREAM = 0xA1
#: A normal jitter is capped at this many standard deviations (bounds the arrival buffer).
NORMAL_JITTER_CAP = 5.0


@njit(cache=True)
def channel_step(k, As, A, every, draws, par, loss, crange, ge_bad, ring, hist, latest,
                 known, last_arr, down, R, ms, out):
    """One control step of every directed link (module docstring).

    Parameters
    ----------
    k : int, the control step.
    As : (>= N, 6) float array, the sensed states (what each vehicle broadcasts).
    A : (>= N, 6) float array, the true states (the range of each link).
    every : int, a broadcast every ``every`` control steps.
    draws : (N, N, 3) float array, this step's draws per link: loss uniform, Gilbert-Elliott
        uniform, jitter (uniform in [0, 1) or standard normal).
    par : (12,) float array, [delay_s, jitter kind (0 none, 1 uniform, 2 normal), jitter
        parameter [s], reorder (0/1), p_good_bad, p_bad_good, loss_good, loss_bad, range
        exponent (<= 0: none), horizon_s, timeout_s, dt [s]].
    loss : (N, N) float array, the Bernoulli loss of each directed link.
    crange : (N,) float array [m], each sender's comm_range.
    ge_bad : (N, N) bool array, Gilbert-Elliott states, updated in place.
    ring : (L, N, N) int64 array, the send step arriving at each future step (-1 none).
    hist : (L, N, 4) float array, the broadcast states of the last L steps.
    latest : (N, N) int64 array, the send step of each link's last arrived message.
    known : (N, N, 4) float array, its content.
    last_arr : (N, N) int64 array, the latest arrival step scheduled per link.
    down : (N, N) bool array, links already reported silent.
    R : (N, N, 4) float array, output: receiver i's estimate of sender j.
    ms : (2,) float array, [the largest message age on a link not down [s], this step's].
    out : (N * N, 3) float array, output: (i, j, age [s]) of the links silent for longer
        than timeout_s now.

    Returns
    -------
    int, the number of rows written into ``out``.
    """
    n = latest.shape[0]
    L = ring.shape[0]
    dt = par[11]
    slot = k % L
    if k % every == 0:
        for j in range(n):
            hist[slot, j, 0] = As[j, 0]
            hist[slot, j, 1] = As[j, 1]
            hist[slot, j, 2] = As[j, 3]
            hist[slot, j, 3] = As[j, 4]
        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                g = draws[i, j, 1]
                if par[4] > 0.0 or par[5] > 0.0:
                    if ge_bad[i, j]:
                        if g < par[5]:
                            ge_bad[i, j] = False
                    elif g < par[4]:
                        ge_bad[i, j] = True
                q_ge = par[7] if ge_bad[i, j] else par[6]
                q_r = 0.0
                if par[8] > 0.0:
                    d = math.hypot(A[i, 0] - A[j, 0], A[i, 1] - A[j, 1])
                    q_r = 1.0 if d >= crange[j] else (d / crange[j]) ** par[8]
                keep = (1.0 - loss[i, j]) * (1.0 - q_ge) * (1.0 - q_r)
                if draws[i, j, 0] < 1.0 - keep:
                    continue
                lat = par[0]
                if par[1] == 1.0:
                    lat += par[2] * draws[i, j, 2]
                elif par[1] == 2.0:
                    lat += min(abs(par[2] * draws[i, j, 2]), 5.0 * par[2])
                steps = int(math.ceil(lat / dt - 1e-9)) if lat > 0.0 else 0
                a = k + steps
                if par[3] == 0.0 and a < last_arr[i, j]:
                    a = last_arr[i, j]
                if a > k + L - 1:
                    a = k + L - 1
                if a > last_arr[i, j]:
                    last_arr[i, j] = a
                s = a % L
                if ring[s, i, j] < k:
                    ring[s, i, j] = k
    horizon, timeout = par[9], par[10]
    nout = 0
    mx = 0.0
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            s = ring[slot, i, j]
            if s >= 0:
                ring[slot, i, j] = -1
                if s > latest[i, j]:
                    latest[i, j] = s
                    h = s % L
                    for c in range(4):
                        known[i, j, c] = hist[h, j, c]
            age = (k - latest[i, j]) * dt
            a = age if age < horizon else horizon
            R[i, j, 0] = known[i, j, 0] + known[i, j, 2] * a
            R[i, j, 1] = known[i, j, 1] + known[i, j, 3] * a
            R[i, j, 2] = known[i, j, 2]
            R[i, j, 3] = known[i, j, 3]
            if down[i, j]:
                continue
            if age > mx:
                mx = age
            if age > timeout + 1e-9:
                down[i, j] = True
                out[nout, 0] = i
                out[nout, 1] = j
                out[nout, 2] = age
                nout += 1
    ms[1] = mx
    if mx > ms[0]:
        ms[0] = mx
    return nout


class Channel:
    """The radio of one run: the channel's state and its seeded draws.

    Parameters
    ----------
    comms : formats.environment.Comms.
    comm_range : (N,) float array [m], each vehicle's comm_range.
    dt : float [s], the control period.
    seed : int, the run's seed (mixed with the channel's stream tag).
    ids : the vehicle ids in array order (``comms.links`` names them).
    """

    def __init__(self, comms, comm_range: np.ndarray, dt: float, seed: int,
                 ids: tuple = ()) -> None:
        n = len(comm_range)
        self.loss = np.full((n, n), float(comms.loss))
        row = {v: k for k, v in enumerate(ids)}
        for a, b, q in comms.links:
            self.loss[row[a], row[b]] = self.loss[row[b], row[a]] = q
        self.n, self.dt = n, float(dt)
        control_hz = 1.0 / self.dt
        rate = comms.rate_hz if comms.rate_hz is not None else control_hz
        self.every = max(1, int(round(control_hz / rate)))
        jk = {"": 0.0, "uniform": 1.0, "normal": 2.0}[comms.jitter_kind]
        jcap = comms.jitter_s * (NORMAL_JITTER_CAP if jk == 2.0 else 1.0)
        b = comms.burst
        self.par = np.array([comms.delay_s, jk, comms.jitter_s, 1.0 if comms.reorder else 0.0,
                             b.p_good_bad if b else 0.0, b.p_bad_good if b else 0.0,
                             b.loss_good if b else 0.0, b.loss_bad if b else 0.0,
                             comms.range_exponent if comms.range_exponent is not None else 0.0,
                             comms.horizon_s, comms.timeout_s, self.dt], float)
        L = int(math.ceil((comms.delay_s + jcap) / self.dt - 1e-9)) + self.every + 2
        self.crange = np.ascontiguousarray(comm_range, float)
        self.ge_bad = np.zeros((n, n), bool)
        self.ring = np.full((L, n, n), -1, np.int64)
        self.hist = np.zeros((L, n, 4))
        self.latest = np.zeros((n, n), np.int64)
        self.known = np.zeros((n, n, 4))
        self.last_arr = np.zeros((n, n), np.int64)
        self.down = np.zeros((n, n), bool)
        self.R = np.zeros((n, n, 4))
        self.ms = np.zeros(2)
        self.out = np.zeros((n * n, 3))
        self._normal = jk == 2.0
        self._rng = np.random.default_rng([int(seed), _CHANNEL_STREAM])
        self._block = np.zeros((0, n, n, 3))
        self._first = True

    @property
    def max_age_s(self) -> float:
        """The largest message age seen on a link that was not down [s]."""
        return float(self.ms[0])

    def _draws(self, k: int) -> np.ndarray:
        b = k % DRAW_BLOCK
        if b == 0 or len(self._block) == 0:
            blk = self._rng.random((DRAW_BLOCK, self.n, self.n, 3))
            if self._normal:
                blk[..., 2] = self._rng.standard_normal((DRAW_BLOCK, self.n, self.n))
            self._block = blk
        return self._block[b]

    def step(self, k: int, As: np.ndarray, A: np.ndarray) -> int:
        """Advance every link by control step ``k``; :attr:`R` then holds the estimates.

        Parameters
        ----------
        k : int, the control step (consecutive from 0).
        As : (>= N, 6) float array, the sensed states (broadcast).
        A : (>= N, 6) float array, the true states (ranges).

        Returns
        -------
        int, the number of links newly silent for longer than the timeout (rows of
        :attr:`out`: receiver row, sender row, message age [s]).
        """
        if self._first:
            self._first = False
            for i in range(self.n):
                self.known[i, :, 0:2] = As[:self.n, 0:2]
                self.known[i, :, 2:4] = As[:self.n, 3:5]
        return channel_step(k, As, A, self.every, self._draws(k), self.par, self.loss, self.crange,
                            self.ge_bad, self.ring, self.hist, self.latest, self.known,
                            self.last_arr, self.down, self.R, self.ms, self.out)
