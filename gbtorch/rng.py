"""Per-trial random streams: trial b's numbers depend only on (seed, trial id, stream, step), never on B.

Each stream is cut into fixed chunks of CHUNK steps; a chunk is drawn from a torch.Generator seeded
by a hash of (seed, trial id, stream name, chunk index). The only state is the step counter the
caller passes, so a checkpoint needs nothing from here and resuming is exact.
"""
from __future__ import annotations

import zlib

import torch

CHUNK = 128
_MASK = (1 << 64) - 1


def _mix(*parts: int) -> int:
    """splitmix64 over a tuple of ints: a well-spread 63-bit seed."""
    h = 0x9E3779B97F4A7C15
    for p in parts:
        h = (h ^ (p & _MASK)) & _MASK
        h = (h + 0x9E3779B97F4A7C15) & _MASK
        h = ((h ^ (h >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        h = ((h ^ (h >> 27)) * 0x94D049BB133111EB) & _MASK
        h = h ^ (h >> 31)
    return h & ((1 << 63) - 1)


def trial_generator(seed: int, trial: int, salt: int | str = 0) -> torch.Generator:
    """A torch.Generator for one trial whose numbers depend on (seed, trial, salt) only, never on B."""
    salt = zlib.crc32(salt.encode()) if isinstance(salt, str) else int(salt)
    return torch.Generator().manual_seed(_mix(int(seed), int(trial), salt))


class TrialRNG:
    """Random numbers for B trials with ids `trial_ids` (default 0..B-1)."""

    def __init__(self, seed: int, trials: int | list[int], dtype=torch.float32, device="cpu"):
        ids = list(range(trials)) if isinstance(trials, int) else [int(i) for i in trials]
        self.seed = int(seed)
        self.trial_ids = ids
        self.dtype = dtype
        self.device = torch.device(device)
        self._cache: dict[tuple, tuple[int, torch.Tensor]] = {}

    @property
    def trials(self) -> int:
        return len(self.trial_ids)

    def _block(self, stream: str, kind: str, chunk: int, shape: tuple[int, ...], length: int) -> torch.Tensor:
        sid = zlib.crc32(stream.encode())
        out = torch.empty((self.trials, length, *shape), dtype=self.dtype)   # filled in place: no stack copy
        draw = torch.randn if kind == "normal" else torch.rand
        for i, b in enumerate(self.trial_ids):
            draw((length, *shape), generator=torch.Generator().manual_seed(_mix(self.seed, b, sid, chunk)), out=out[i])
        return out.to(self.device)

    def _draw(self, stream: str, kind: str, t: int, shape) -> torch.Tensor:
        block, off = self.chunk(stream, kind, t, shape)
        return block[:, off]

    def chunk(self, stream: str, kind: str, t: int, shape=()) -> tuple[torch.Tensor, int]:
        """The (B, CHUNK, *shape) block of `kind` ("normal" or "uniform") draws that holds step t, and t's
        index in it: a caller may transform a whole block once (e.g. scale it) instead of every step."""
        shape = tuple(shape)
        key = (stream, kind, shape)
        c, off = divmod(int(t), CHUNK)
        hit = self._cache.get(key)
        if hit is None or hit[0] != c:
            hit = self._cache[key] = None        # the old block goes first: two at once would double the peak memory
            hit = self._cache[key] = (c, self._block(stream, kind, c, shape, CHUNK))
        return hit[1], off

    def normal(self, stream: str, t: int, shape=()) -> torch.Tensor:
        """(B, *shape) standard normals for step t of `stream`."""
        return self._draw(stream, "normal", t, shape)

    def uniform(self, stream: str, t: int, shape=()) -> torch.Tensor:
        """(B, *shape) uniforms in [0, 1) for step t of `stream`."""
        return self._draw(stream, "uniform", t, shape)

    def once_normal(self, stream: str, shape=()) -> torch.Tensor:
        """(B, *shape) normals drawn once (initial values), independent of the stepped streams."""
        return self._block(stream, "normal", -1, tuple(shape), 1)[:, 0]

    def once_uniform(self, stream: str, shape=()) -> torch.Tensor:
        """(B, *shape) uniforms drawn once."""
        return self._block(stream, "uniform", -1, tuple(shape), 1)[:, 0]
