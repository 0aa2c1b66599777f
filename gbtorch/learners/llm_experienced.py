"""The LLM's rules "annealed" and "blend" (issue 11; benchmarks/llm_rules.py), eager, as functions of the
LocallyLinearMap `llm` (llm.py), which keeps c_k, the unit's accumulated responsibility, in its buffer `resp`:
beta_k = c_k / (c_k + ANNEAL) moves its error from the local to the blended one, the step uses
r_k = a_k / (a_max + (1 - a_max) s_k) (a young unit learns as if it were the nearest while s_k < 1), and
rate_k = eta max(1 / (1 + c_k / FAST), min(1, LATE / eta) / sqrt(1 + c_k / DECAY)):
  e_k = q - [(1 - beta_k) g_k(x) + beta_k g(x)],  o_k += 2 rate_k w r_k e_k,  W_k += 2 rate_k w r_k e_k z_k^T.
Per unit that is (r_k / a_k) rate_k times the gradient of (1 - beta_k) E_local + beta_k E_w^Q; an
experienced unit takes plain SGD steps on E_w^Q (6.2.3) with a rate falling as 1/sqrt(c_k).
"annealed": s_k = c_k / (c_k + FADE), the young-unit boost at every rate. "blend": the boost only belongs
to the fast transient of high rates, s_k = 1 - (1 - c_k / (c_k + FADE)) clamp(eta / LATE - 1, 0, 1): none
for eta <= LATE (on the BHA at eta = 0.05 the boost cost 0.44 -> 0.84 cm after 45000 samples), annealed's
for eta >= 2 LATE.
"""
from __future__ import annotations

import torch

ANNEAL, FADE, FAST, LATE, DECAY = 50.0, 1000.0, 20.0, 0.1, 1000.0
EXPERIENCED = ("annealed", "blend")         # the rules that keep c_k (`resp`)


def experienced_error(llm, x: torch.Tensor, q: torch.Tensor):
    """The shared part of "annealed" and "blend": z slices, a, c_k and e_k = q - [(1 - beta_k) g_k + beta_k g]."""
    z, neg_sq = llm._point_activations(x)                               # (B, 1, n, K), (B, 1, K)
    a = torch.softmax(neg_sq, dim=-1)                                    # (B, 1, K)
    _, Ws, o = llm._derived()
    zs = z.unbind(2)
    c = llm.resp.unsqueeze(1)                                           # (B, 1, K)
    gk = llm._point_outputs(zs, Ws, o)                                  # g_k(x), (B, m, K)
    g = llm._blend(gk, a).unsqueeze(-1)                                 # g(x), (B, m, 1)
    beta = c / (c + ANNEAL)
    return zs, a, c, q.unsqueeze(-1) - (gk + beta * (g - gk)), Ws, o


def apply_step(llm, step: torch.Tensor, zs, a: torch.Tensor, Ws, o: torch.Tensor) -> None:
    o.add_(step)
    for Wi, zi in zip(Ws, zs):                                           # W_k += step_k z_k^T, by coordinate
        Wi.addcmul_(step, zi)
    llm.resp.add_(a[:, 0])


def update_annealed(llm, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
    zs, a, c, e, Ws, o = experienced_error(llm, x, q)
    amax = a.amax(-1, keepdim=True)
    r = a / (amax + (1 - amax) * (c / (c + FADE)))
    eta = lr.reshape(-1, 1, 1) if torch.is_tensor(lr) else torch.tensor(float(lr), dtype=a.dtype)
    late = torch.clamp(LATE / eta, max=1.0) * torch.rsqrt(1.0 + c / DECAY)
    rate = eta * torch.maximum(1.0 / (1.0 + c / FAST), late)
    apply_step(llm, (2 * rate * w.reshape(-1, 1, 1) * r) * e, zs, a, Ws, o)          # (B, m, K)


def update_blend(llm, x: torch.Tensor, q: torch.Tensor, w: torch.Tensor, lr) -> None:
    """ "blend", written as r_k = a_k / (1 - (1 - a_max) young_k) with young_k = (1 - c_k / (c_k + FADE))
    clamp(eta / LATE - 1, 0, 1), so that with a float eta <= LATE (every preset) r = a, and rate_k =
    eta / sqrt(1 + c_k / DECAY) (the transient 1 / (1 + c_k / FAST) is below it for c_k >= 0): about half the
    ops of the general form."""
    zs, a, c, e, Ws, o = experienced_error(llm, x, q)
    if torch.is_tensor(lr):
        eta = lr.reshape(-1, 1, 1)
        boost, late = torch.clamp(eta / LATE - 1, 0.0, 1.0), torch.clamp(LATE / eta, max=1.0)
    else:
        eta = float(lr)
        boost, late = min(1.0, max(0.0, eta / LATE - 1)), min(1.0, LATE / eta)
    r = a
    if torch.is_tensor(boost) or boost > 0:
        r = a / (1 - (1 - a.amax(-1, keepdim=True)) * ((1 - c / (c + FADE)) * boost))
    rate = torch.rsqrt(c / DECAY + 1.0)
    if torch.is_tensor(late) or late < 1:
        rate = torch.maximum(1.0 / (1.0 + c / FAST), late * rate)
    apply_step(llm, ((2 * eta) * w.reshape(-1, 1, 1) * r * rate) * e, zs, a, Ws, o)

