"""The channel's random draws: latency and loss per link, message by message slot.

A link's draws are a seeded field over (control step, vehicle): whether a message sent
at step k to (or from) vehicle i would be lost, and how many steps it would take. Each
kind of draw (the loss uniforms, the latencies, the Gilbert-Elliott chain) has its own
stream of :class:`numpy.random.Generator` (PCG64 from ``SeedSequence(seed, spawn_key=
(link, kind))``), consumed row by row in step order: the draws do not depend on how the
run is cut into blocks, on which steps a message is actually sent, or on the other
models of the link, so that two variants of a study with the same channel seed (a
dynamic and a static trigger, a 10 Hz beacon and the CAM rules) see the same channel.

The closed forms the tests check the draws against are here too:
:func:`latency_mean` and :func:`delivery_probability`.
"""

from __future__ import annotations

import numpy as np

LINKS = ("broadcast", "input")
_KINDS = {"loss": 0, "latency": 1, "chain": 2}


def steps_of(seconds, dt: float):
    """Control steps a latency takes: a message sent at step k is there at step
    ``k + ceil(latency / dt)`` (to within 1e-9 of a step, so that 20 ms at 1 ms is 20)."""
    return np.ceil(np.asarray(seconds, dtype=float) / dt - 1e-9).astype(np.int64)


def delivery_probability(distance_m, range_m: float):
    """Probability that a message is received at ``distance_m`` from its sender: the
    802.11p reception model of Killat and Hartenstein (2009), Nakagami-m fading with
    m = 3 and a path-loss exponent of 2, fitted to highway measurements:
    ``P(x) = exp(-3 (x/R)^2) (1 + 3 (x/R)^2 + 4.5 (x/R)^4)``, with R the distance at
    which the mean received power meets the reception threshold (``range_m``).

    M. Killat, H. Hartenstein, "An Empirical Model for Probability of Packet Reception
    in Vehicular Ad Hoc Networks", EURASIP Journal on Wireless Communications and
    Networking, 2009, article 721301, doi:10.1155/2009/721301."""
    q = (np.asarray(distance_m, dtype=float) / range_m) ** 2
    return np.exp(-3.0 * q) * (1.0 + 3.0 * q + 4.5 * q * q)


def latency_mean(link) -> float:
    """The mean of a link's latency model [s] (before ``max_latency_s`` drops the late
    ones)."""
    if link.latency == "constant":
        return link.latency_s
    if link.latency == "uniform":
        return 0.5 * (link.latency_min_s + link.latency_max_s)
    if link.latency == "gamma":
        return link.latency_s
    return float(np.mean(link.latency_table))


class LinkDraws:
    """The draws of one link for ``n`` vehicles (see the module docstring)."""

    def __init__(self, link, which: int, seed: int, n: int, dt: float):
        self.link, self.n, self.dt = link, n, dt
        ss = lambda kind: np.random.SeedSequence(seed, spawn_key=(which, _KINDS[kind]))  # noqa: E731
        self._loss_rng = np.random.Generator(np.random.PCG64(ss("loss")))
        self._lat_rng = np.random.Generator(np.random.PCG64(ss("latency")))
        self._chain_rng = np.random.Generator(np.random.PCG64(ss("chain")))
        self.max_steps = int(steps_of(link.max_latency_s, dt))
        self.constant_latency = link.latency == "constant"
        self.no_loss = link.loss == "bernoulli" and link.loss_p == 0.0
        if link.loss == "gilbert_elliott":
            # the chain moves every control step: bad -> good with p_bg (mean time in the
            # bad state burst_s), good -> bad with p_gb, which makes the stationary share
            # of the bad state (every message lost) equal to loss_p
            self.p_bg = min(dt / link.burst_s, 1.0)
            pi = link.loss_p
            self.p_gb = min(self.p_bg * pi / (1.0 - pi), 1.0)
            # the chain starts in its stationary distribution
            self.bad = self._chain_rng.random(n) < pi
        self.table = np.asarray(link.latency_table, dtype=float)

    def latency_s(self, n_steps: int) -> np.ndarray:
        """The next ``n_steps`` rows of latencies [s], (n_steps, n)."""
        link, shape = self.link, (n_steps, self.n)
        if link.latency == "constant":
            return np.full(shape, link.latency_s)
        if link.latency == "uniform":
            return self._lat_rng.uniform(link.latency_min_s, link.latency_max_s, shape)
        if link.latency == "gamma":
            k = link.latency_shape
            return self._lat_rng.gamma(k, link.latency_s / k, shape)
        return self.table[self._lat_rng.integers(0, self.table.size, shape)]

    def latency_steps(self, n_steps: int) -> np.ndarray:
        """The next rows of latencies in control steps, int64 (n_steps, n); a latency
        above ``max_latency_s`` is ``max_steps + 1`` (the message is dropped)."""
        if self.constant_latency:
            s = int(steps_of(self.link.latency_s, self.dt))
            return np.full((n_steps, self.n), s if s <= self.max_steps else self.max_steps + 1,
                           dtype=np.int64)
        steps = steps_of(self.latency_s(n_steps), self.dt)
        return np.minimum(steps, self.max_steps + 1)

    def loss_uniforms(self, n_steps: int) -> np.ndarray:
        """The next rows of the loss uniforms in [0, 1), (n_steps, n)."""
        return self._loss_rng.random((n_steps, self.n))

    def chain(self, n_steps: int) -> np.ndarray:
        """The Gilbert-Elliott chain's next ``n_steps`` states (True: bad), (n_steps, n)."""
        u = self._chain_rng.random((n_steps, self.n))
        out = np.empty((n_steps, self.n), dtype=bool)
        bad = self.bad
        for s in range(n_steps):
            bad = np.where(bad, u[s] >= self.p_bg, u[s] < self.p_gb)
            out[s] = bad
        self.bad = bad
        return out

    def lost(self, n_steps: int, distance_m: np.ndarray | None = None) -> np.ndarray:
        """Whether a message of each of the next ``n_steps`` rows is lost, (n_steps, n):
        Bernoulli, the Gilbert-Elliott chain's bad state, or the delivery curve at
        ``distance_m`` ((n_steps, n) or (n,)), and dropped where late."""
        link = self.link
        if self.no_loss:
            return np.zeros((n_steps, self.n), dtype=bool)
        if link.loss == "bernoulli":
            return self.loss_uniforms(n_steps) < link.loss_p
        if link.loss == "gilbert_elliott":
            return self.chain(n_steps)
        p = delivery_probability(distance_m, link.range_m)
        return self.loss_uniforms(n_steps) >= p


def burst_lengths(lost: np.ndarray) -> np.ndarray:
    """The lengths of the runs of True in a 1-d boolean sequence (bursts of losses)."""
    x = np.concatenate(([False], np.asarray(lost, dtype=bool), [False]))
    d = np.diff(x.astype(np.int8))
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


def gamma_cdf(x, shape: float, mean: float):
    """The gamma distribution's CDF (scipy's regularized incomplete gamma function)."""
    from scipy.special import gammainc

    return gammainc(shape, np.asarray(x, dtype=float) / (mean / shape))


def ge_mean_burst_steps(link, dt: float) -> float:
    """Mean length of a Gilbert-Elliott bad spell in control steps: 1 / p_bg."""
    return 1.0 / min(dt / link.burst_s, 1.0)


__all__ = ["LINKS", "LinkDraws", "burst_lengths", "delivery_probability", "gamma_cdf",
           "ge_mean_burst_steps", "latency_mean", "steps_of"]
