"""The LLM's online step (llm.py) as pure functions of its tensors, branchless, for torch.compile (issue 13).

Same formulas as LocallyLinearMap's eager path (thesis Sec. 6.2.3; rules "local", "gradient", "annealed", "blend"):
z_k = (x - p_k)/d, a = softmax(-||z_k||^2), g_k = W_k z_k + o_k, g = sum_k a_k g_k. Unit insertion is
written without a branch: every sample computes g(x) and the Jacobian J(x), and the trials whose x is d or
farther from all their prototypes write p = x, o = g(x), W = d J(x) into slot count[b] by a mask, so the
shapes never change and the compiled graph never breaks. The caller keeps count < capacity (the slot
past the last would silently drop the unit). Layout as llm.py, units innermost: W (B, m, n, K), o (B, m, K),
prototypes PT (B, n, K).
Numbers agree with the eager path to float rounding (the order of a few sums differs), not bit for bit.
"""
from __future__ import annotations

import torch

ANNEAL, FADE, FAST, LATE, DECAY = 50.0, 1000.0, 20.0, 0.1, 1000.0     # LocallyLinearMap's "annealed"/"blend" constants


def offsets(x: torch.Tensor, PT: torch.Tensor, d: float):
    """x (B, n), PT (B, n, K) -> z = (x - p_k)/d (B, n, K) and -||z_k||^2 (B, K)."""
    z = (x.unsqueeze(-1) - PT) / d
    return z, -(z * z).sum(1)


def local_outputs(z: torch.Tensor, W: torch.Tensor, o: torch.Tensor) -> torch.Tensor:
    """g_k = W_k z_k + o_k, (B, m, K), summed coordinate by coordinate as llm.py does."""
    h = o + W[:, :, 0] * z[:, None, 0]
    for i in range(1, z.shape[1]):
        h = h + W[:, :, i] * z[:, None, i]
    return h


def forward(x: torch.Tensor, PT: torch.Tensor, W: torch.Tensor, o: torch.Tensor, d: float) -> torch.Tensor:
    """g(x) for one point per trial, x (B, n) -> (B, m)."""
    z, neg = offsets(x, PT, d)
    return (local_outputs(z, W, o) * torch.softmax(neg, -1).unsqueeze(1)).sum(-1)


def learn(x, q, w, lr, PT, W, o, count, resp, d: float, rule: str):
    """Insert a unit where x is new, then one step of `rule` on (x, q) with weight w (B,); lr a float or (B,).
    Returns the new (PT, W, o, count, resp) (resp None unless rule is "annealed" or "blend")."""
    K = PT.shape[2]
    z, neg = offsets(x, PT, d)
    need = neg.amax(-1) <= -1.0                                        # ||z_k|| >= 1 for every k
    a = torch.softmax(neg, -1)
    h = local_outputs(z, W, o)
    g = (h * a.unsqueeze(1)).sum(-1)                                   # g(x), (B, m)
    # new W = d J(x), J = sum_k a_k W_k / d - (2/d) sum_k a_k h_k (z_k - zbar)^T, as one sum over the units
    zbar = (a.unsqueeze(1) * z).sum(-1, keepdim=True)                  # (B, n, 1)
    w_new = (a[:, None, None] * (W - 2 * h.unsqueeze(2) * (z - zbar).unsqueeze(1))).sum(-1)      # (B, m, n)
    slot = (torch.arange(K, device=count.device) == count.unsqueeze(-1)) & need.unsqueeze(-1)     # (B, K)
    PT = torch.where(slot.unsqueeze(1), x.unsqueeze(-1), PT)
    W = torch.where(slot[:, None, None], w_new.unsqueeze(-1), W)
    o = torch.where(slot.unsqueeze(1), g.unsqueeze(-1), o)
    count = count + need
    z = torch.where(slot.unsqueeze(1), 0.0, z)                         # the new unit sits at x: z = 0, g_k = g(x)
    h = torch.where(slot.unsqueeze(1), g.unsqueeze(-1), h)
    a = torch.softmax(torch.where(slot, 0.0, neg), -1)
    rate = lr.reshape(-1, 1, 1) if torch.is_tensor(lr) else lr
    if rule == "local":
        step = (2 * rate * w.reshape(-1, 1, 1)) * a.unsqueeze(1) * (q.unsqueeze(-1) - h)
    elif rule == "gradient":
        e = q - (h * a.unsqueeze(1)).sum(-1)
        step = (2 * rate * w.reshape(-1, 1, 1)) * a.unsqueeze(1) * e.unsqueeze(-1)
    else:                                                    # "annealed" / "blend", llm.py's _update_annealed
        c = resp.unsqueeze(1)
        a1 = a.unsqueeze(1)
        gb = (h * a1).sum(-1, keepdim=True)
        e = q.unsqueeze(-1) - (h + c / (c + ANNEAL) * (gb - h))
        amax = a1.amax(-1, keepdim=True)
        eta = rate if torch.is_tensor(rate) else torch.tensor(float(rate), dtype=a.dtype, device=a.device)
        s = c / (c + FADE)
        if rule == "blend":
            s = 1 - (1 - s) * torch.clamp(eta / LATE - 1, 0.0, 1.0)
        r = a1 / (amax + (1 - amax) * s)
        late = torch.clamp(LATE / eta, max=1.0) * torch.rsqrt(1.0 + c / DECAY)
        rate_k = eta * torch.maximum(1.0 / (1.0 + c / FAST), late)
        step = (2 * rate_k * w.reshape(-1, 1, 1) * r) * e
        resp = resp + a
    o = o + step
    W = W + step.unsqueeze(2) * z.unsqueeze(1)
    return PT, W, o, count, resp
