"""A plain NumPy reference of goal babbling (thesis Algorithms 1, 2 and 3): one trial, float64, Python loops.

Written from the thesis text and sharing no code with gbtorch's loops, weights, perturbation or
learners. tests/test_reference.py holds gbtorch's batched loops to it sample by sample; it is also the
NumPy yardstick for speed (`python benchmarks/reference.py` prints its samples/s on a planar arm).
The world comes in as `step(q_cmd) -> (q, x)` (executed action, observed outcome) and the random
numbers as a draws object (`goal(t)`, `home(t)`, `init(shape)`, `walk(t, shape)`), so a test can feed
both implementations the same draws.
"""
from __future__ import annotations

import itertools
import math
import time

import numpy as np


# -- plants and draws for standalone use -----------------------------------------------------------------
def planar_fk(q: np.ndarray, length: float = 1.0) -> np.ndarray:
    """Planar arm tip (Sec. 2.1): x = sum_i (L/m) (cos, sin)(q_1 + ... + q_i); q (..., m) -> (..., 2)."""
    phi = np.cumsum(q, axis=-1)
    seg = length / q.shape[-1]
    return seg * np.stack([np.cos(phi).sum(-1), np.sin(phi).sum(-1)], -1)


def psi(x: np.ndarray) -> np.ndarray:
    """Internal coordinates (Sec. 7.2): (sgn(x_3) ||x||, angle(x, u_1), angle(x, u_2)), sgn(0) = +1."""
    r = np.linalg.norm(x)
    c1, c2 = (min(1.0, max(-1.0, c / r)) for c in x[:2])
    return np.array([r if x[2] >= 0 else -r, math.acos(c1), math.acos(c2)])


def planar_home(m: int) -> np.ndarray:
    """Ch. 6 home posture: q_1 = -pi/3, q_i = 2 pi / (3 (m - 1))."""
    return np.array([-math.pi / 3] + [2 * math.pi / (3 * (m - 1))] * (m - 1))


class NumpyDraws:
    """Random numbers from one numpy Generator (the order of calls is the stream)."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def goal(self, t):
        return self.rng.random()

    def home(self, t):
        return self.rng.random()

    def init(self, shape):
        return self.rng.standard_normal(shape)

    def walk(self, t, shape):
        return self.rng.standard_normal(shape)


def lerp(a, b, f):
    """(1 - f) a + f b, exact at both ends and where a == b (so a goal drawn twice gives a zero step)."""
    return a + f * (b - a) if f < 0.5 else b - (1 - f) * (b - a)


# -- weights (6.4-6.6) -----------------------------------------------------------------------------------
def weight(dxs: np.ndarray, dx: np.ndarray, dq: np.ndarray, goal_directed: bool) -> float:
    """w_dir * w_eff (6.4-6.6); homeward: w_eff alone. Zero motion: 0; zero intended step: w_dir = 1."""
    nx, nq = np.linalg.norm(dx), np.linalg.norm(dq)
    if nx == 0 or nq == 0:
        return 0.0
    w_eff = nx / nq                                                         # (6.5)
    ns = np.linalg.norm(dxs)
    if not goal_directed or ns == 0:
        return float(w_eff)
    cos = min(1.0, max(-1.0, float(dxs @ dx) / (ns * nx)))
    return 0.5 * (1.0 + cos) * w_eff                                        # (6.4) * (6.5)


# -- exploratory perturbation (6.8-6.11, Sec. 7.2) --------------------------------------------------------
class Perturbation:
    """E_t(x) = A x + b; entries start N(0, s^2) and walk e <- sqrt(s^2/(s^2+sd^2)) (e + N(0, sd^2))."""

    def __init__(self, draws, m, n, sigma_a, sigma_delta_a, sigma_b=None, sigma_delta_b=None):
        self.draws, self.n = draws, n
        self.sa, self.sda = sigma_a, sigma_delta_a
        self.sb = sigma_a if sigma_b is None else sigma_b
        self.sdb = sigma_delta_a if sigma_delta_b is None else sigma_delta_b
        e = draws.init((m, n + 1))                                          # (6.9): [A | b] together
        self.A, self.b = self.sa * e[:, :n], self.sb * e[:, n]

    def __call__(self, x):
        return self.A @ x + self.b

    def step(self, t):
        e = self.draws.walk(t, (self.A.shape[0], self.n + 1))               # (6.10), (6.11)
        self.A = math.sqrt(self.sa**2 / (self.sa**2 + self.sda**2)) * (self.A + self.sda * e[:, :self.n])
        self.b = math.sqrt(self.sb**2 / (self.sb**2 + self.sdb**2)) * (self.b + self.sdb * e[:, self.n])


# -- locally linear map (Sec. 6.2.3) ----------------------------------------------------------------------
class LLM:
    """g(x) = sum_k b_k (W_k (x - p_k)/d + o_k) / sum_k b_k, b_k = exp(-||(x - p_k)/d||^2).

    One unit at x_home with W = 0, o = q_home. A training input d or farther from every prototype becomes
    a unit with o = g(x) and W = d * dg/dx (same output and Jacobian there). Online step with rate eta on
    w ||q - g(x)||^2 ("gradient") or on w sum_k a_k ||q - (W_k z_k + o_k)||^2 ("local"); "annealed" and
    "blend" as gbtorch/learners/llm.py states them (per-unit blend of the two by experience, with a per-unit
    rate; "blend" boosts young units only at rates above 0.1)."""

    def __init__(self, q_home, x_home, d=0.1, rule="local"):
        self.d, self.rule = d, rule
        self.P = np.array([x_home], dtype=float)                            # prototypes (K, n)
        self.W = np.zeros((1, len(q_home), len(x_home)))                    # (K, m, n)
        self.o = np.array([q_home], dtype=float)                            # (K, m)
        self.c = np.zeros(1)                                                # "annealed": experience per unit

    def _parts(self, x):
        z = (x - self.P) / self.d
        s = -(z * z).sum(1)
        b = np.exp(s - s.max())
        a = b / b.sum()
        h = np.einsum("kmn,kn->km", self.W, z) + self.o                     # local models W_k z_k + o_k
        return z, a, h

    def __call__(self, x):
        _, a, h = self._parts(x)
        return a @ h

    def jacobian(self, x):
        """dg/dx = sum_k a_k W_k / d + sum_k h_k (da_k/dx)^T, da_k/dx = -(2/d) a_k (z_k - sum_j a_j z_j)."""
        z, a, h = self._parts(x)
        zbar = a @ z
        J = np.einsum("k,kmn->mn", a, self.W) / self.d
        for k in range(len(a)):
            J -= (2 / self.d) * a[k] * np.outer(h[k], z[k] - zbar)
        return J

    def learn(self, x, q, w, eta):
        if np.linalg.norm(x - self.P, axis=1).min() >= self.d:             # insert a unit at x
            o_new, W_new = self(x), self.d * self.jacobian(x)
            self.P = np.vstack([self.P, x])
            self.W = np.concatenate([self.W, W_new[None]])
            self.o = np.vstack([self.o, o_new])
            self.c = np.append(self.c, 0.0)
        z, a, h = self._parts(x)
        if self.rule in ("annealed", "blend"):                             # llm.py's "annealed" comment
            c = self.c
            beta = c / (c + 50.0)
            err = q - ((1 - beta)[:, None] * h + beta[:, None] * (a @ h))
            settled = c / (c + 1000.0)                                      # 1: the unit no longer boosted
            if self.rule == "blend":                                        # the boost: none at eta <= 0.1
                settled = 1 - (1 - settled) * min(1.0, max(0.0, eta / 0.1 - 1))
            r = a / (a.max() + (1 - a.max()) * settled)
            rate = eta * np.maximum(1 / (1 + c / 20.0), min(1.0, 0.1 / eta) / np.sqrt(1 + c / 1000.0))
            step = 2 * rate[:, None] * w * r[:, None] * err
            self.c = c + a
        else:
            err = q - h if self.rule == "local" else np.broadcast_to(q - a @ h, h.shape)
            step = 2 * eta * w * a[:, None] * err                           # -eta dE/do_k
        self.o = self.o + step
        self.W = self.W + step[:, :, None] * z[:, None, :]                  # -eta dE/dW_k


# -- Algorithm 2 (Sec. 6.2) -------------------------------------------------------------------------------
def online_goal_babbling(step, g, goals, q_home, x_home, samples, draws, *, L=25, p_home=0.1, sigma=0.05,
                         sigma_delta=0.005, sigma_b=None, sigma_delta_b=None, eta=0.1, record=None):
    """Algorithm 2 for `samples` samples; `record(t, sample)` gets a dict after every sample."""
    K, m, n = len(goals), len(q_home), len(x_home)
    E = Perturbation(draws, m, n, sigma, sigma_delta, sigma_b, sigma_delta_b)
    x_e, q_e, G = x_home, q_home, True                     # origin of the next movement; first goal-directed
    x_prev, q_prev, xs_prev = x_home, q_home, x_home
    t = 0
    while True:
        if G:
            x_new = goals[min(int(draws.goal(t) * K), K - 1)]
        for l in range(1, L + 1):
            if G:
                xs = lerp(x_e, x_new, l / L)                                  # (6.3)
                q_cmd = g(xs) + E(xs)                                        # (6.2)
            else:
                q_cmd = lerp(q_e, q_home, l / L)                              # (6.7)
            q, x = step(q_cmd)
            xs_t = xs if G else x                                            # homeward: virtual goal x* = x
            w = weight(xs_t - xs_prev, x - x_prev, q - q_prev, G)            # (6.6)
            g.learn(x, q, w, eta)
            E.step(t)                                                        # (6.11)
            if record is not None:
                record(t, dict(q_cmd=q_cmd, q=q, x=x, w=w, A=E.A, b=E.b, goal_directed=G))
            x_prev, q_prev, xs_prev = x, q, xs_t
            t += 1
            if t == samples:
                return g
        if G:
            x_e, q_e = x_new, q
            G = not draws.home(t) < p_home
        else:
            x_e, q_e, G = x_home, q_home, True


# -- Algorithm 3 (Sec. 7.2) -------------------------------------------------------------------------------
def _toward(a, b, delta):
    """(7.1)/(7.3): a step of length delta from a toward b; b itself if a was closer than delta."""
    dist = np.linalg.norm(b - a)
    return (b, True) if dist <= delta else (a + delta / dist * (b - a), False)


def modified_online_goal_babbling(step, g, goals, q_home, x_home, samples, draws, *, delta_psi, delta_q,
                                  p_home=0.1, sigma, sigma_delta, sigma_b=None, sigma_delta_b=None, eta,
                                  psi=lambda x: x, record=None):
    """Algorithm 3 for `samples` samples: homogeneous steps, learning from the executed q, goals and
    observations in internal coordinates psi (identity by default)."""
    goals_psi = [psi(x) for x in goals]
    K, m = len(goals), len(q_home)
    psi_home = psi(x_home)
    E = Perturbation(draws, m, len(psi_home), sigma, sigma_delta, sigma_b, sigma_delta_b)
    psi_t, q_star, G = psi_home, q_home, True              # psi*_0 = psi_home, q*_0 = q_home
    p_prev, q_prev, ps_prev = psi_home, q_home, psi_home
    end = goals_psi[min(int(draws.goal(0) * K), K - 1)]
    for t in range(samples):
        if G:
            psi_t, arrived = _toward(psi_t, end, delta_psi)                  # (7.1)
            q_star = g(psi_t) + E(psi_t)                                     # (7.2)
        else:
            q_star, arrived = _toward(q_star, q_home, delta_q)               # (7.3)
        q, x = step(q_star)                                                  # learn from q, never q*
        p = psi(x)
        ps_t = psi_t if G else p
        w = weight(ps_t - ps_prev, p - p_prev, q - q_prev, G)
        g.learn(p, q, w, eta)
        E.step(t)
        if record is not None:
            record(t, dict(q_cmd=q_star, q=q, x=x, psi=p, w=w, A=E.A, b=E.b, goal_directed=G))
        p_prev, q_prev, ps_prev = p, q, ps_t
        if arrived:
            if G:
                G = not draws.home(t + 1) < p_home
            else:
                psi_t, G = psi_home, True
            if G:
                end = goals_psi[min(int(draws.goal(t + 1) * K), K - 1)]
    return g


# -- Algorithm 1 (Sec. 5.2-5.4) with the polynomial learner ------------------------------------------------
class Polynomial:
    """g(x) = W^T phi(x), phi = all monomials up to degree P in itertools.combinations_with_replacement order."""

    def __init__(self, W, degree):
        self.W, self.degree = np.array(W, dtype=float), degree

    def features(self, x):
        n = len(x)
        monos = [c for d in range(self.degree + 1) for c in itertools.combinations_with_replacement(range(n), d)]
        return np.array([np.prod([x[i] for i in c]) for c in monos])

    def __call__(self, x):
        return self.W.T @ self.features(x)


def linear_path(points, L):
    """(5.4): end-points linked by L steps each; (K-1) L + 1 targets, both ends included."""
    out = [lerp(points[j], points[j + 1], l / L) for j in range(len(points) - 1) for l in range(L)]
    return np.array(out + [points[-1]])


def epoch_goal_babbling(step, g, goals, q_home, x_home, epochs, path, variation, *, V=20, R=0.2, lr=0.2):
    """Algorithm 1: per epoch a path (path(epoch) -> (T, n)), V variations g + E^v with max_k |E^v_i(x*_k)| = R
    (variation(epoch) -> (A (V, m, n), b (V, m)) of normals, scaled here), weighted examples (5.7-5.9) plus
    the home example with weight 1 per variation (5.10), one gradient step with rate lr on
    1/(2N) sum w ||q - g(x)||^2 with N = V T generated samples."""
    for ep in range(1, epochs + 1):
        xs = path(ep)
        A, b = variation(ep)
        data = []
        for v in range(V):
            e = goals @ A[v].T + b[v]                                        # E^v on X*, (K, m)
            scale = R / np.abs(e).max(0)
            Av, bv = A[v] * scale[:, None], b[v] * scale
            qv, xv = zip(*[step(g(x) + Av @ x + bv) for x in xs])            # (5.5), (5.6)
            for t in range(1, len(xs)):
                data.append((xv[t], qv[t], weight(xs[t] - xs[t - 1], xv[t] - xv[t - 1], qv[t] - qv[t - 1], True)))
            data.append((x_home, q_home, 1.0))                               # (5.10)
        N = V * len(xs)
        grad = sum(w * np.outer(g.features(x), q - g(x)) for x, q, w in data)
        g.W = g.W + lr / N * grad
    return g


def _speed(m: int = 20, samples: int = 5000, rule: str = "blend") -> float:
    """Samples/s of Algorithm 2 with the LLM (`rule`) on the ch. 6 planar arm (the NumPy yardstick)."""
    from itertools import product

    goals = np.array(list(product([0.10, 0.25, 0.40, 0.55, 0.70], [-0.30, -0.15, 0.0, 0.15, 0.30])))
    q_home = planar_home(m)
    x_home = planar_fk(q_home)
    s = 0.05 * math.sqrt(3) / math.sqrt((m + 1) / 2)
    t0 = time.perf_counter()
    online_goal_babbling(lambda q: (q, planar_fk(q)), LLM(q_home, x_home, rule=rule), goals, q_home, x_home, samples,
                         NumpyDraws(0), sigma=s, sigma_delta=0.1 * s)
    return samples / (time.perf_counter() - t0)


if __name__ == "__main__":
    for m in (5, 20):
        print(f"NumPy reference, Algorithm 2, planar m = {m}: {_speed(m):,.0f} samples/s")
