"""The one construction path: build(config or spec) -> Run (plant, goals, learner, loop), and spec_of(loop),
the resolved spec of a run: plain data (home, goals and LLM radius resolved, the learner as its record)
that builds the same run again. A preset, CLI flags and a checkpoint (its spec + states) all go through
build; a checkpoint adds `state`, loaded as each part is built.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .. import config as C
from ..babbling import online
from ..errors import ConfigError
from ..plants.pose import layout_of
from .goals import build_goals
from .learners import build_model, join, record, split, task_for
from .plants import build_plant, coords_of, section_of


@dataclass
class Run:
    """A built run. `model` is the learned model, `learner` what takes cartesian goals (the same object unless
    the loop learns in internal coordinates, Sec. 7.2)."""

    config: dict
    plant: object
    goals: torch.Tensor
    model: object
    learner: object
    loop: object

    @property
    def spec(self) -> dict:
        return spec_of(self.loop, self.config)


def make_loop(plant, learner, goals, params, seed: int, trials=None):
    """The babbling loop of a run (Algorithm 2, or 3 for ModifiedParams); every run's loop is made here."""
    return online.make_loop(plant, learner, goals, params, seed=seed, trials=trials)


def load_state(obj, state: dict, what: str, whose: str = "the saved") -> None:
    """obj.load_state_dict(state), a misfit as a ConfigError naming `what`."""
    try:
        obj.load_state_dict(state)
    except (RuntimeError, KeyError) as e:
        lines = str(e).strip().splitlines()
        raise ConfigError(f"{whose} {what} state does not fit this {what}: "
                          f"{' '.join(s.strip() for s in lines[:2])[:200]}") from None


def build(cfg: dict, device=None, *, state: dict | None = None, plant=None) -> Run:
    """Plant, goals, learner and loop from a config or spec, on `device` (default the run's).

    `state` ({"plant", "learner", "loop"} state dicts, a checkpoint's) is loaded into each part as it is built;
    a new run (no state) is checked: home near a limit or singular, goals against the plant. `plant`: use
    this plant instead of building one (the caller checks that it fits)."""
    cfg = C.validate(cfg, "configuration")
    run = C.run_settings(cfg)
    dtype, device = C.dtype_of(run["dtype"]), C.device_of(device or run["device"])
    gcfg = cfg.get("goals", {})
    if plant is None:
        plant = build_plant(cfg.get("plant", {}), dtype, goals=gcfg, warn=state is None)
        if state is not None and state["plant"] is not None:       # a format-1 checkpoint has none
            load_state(plant, state["plant"], "plant")
    goals = build_goals(gcfg, plant.outcome_dim, coords_of(section_of(plant), plant), dtype,
                        plant=plant if state is None else None, layout=layout_of(plant))
    coords = C.loop_coords(cfg)
    model = build_model(cfg.get("learner", {}), task_for(plant, run["trials"], coords), dtype)
    if state is not None:
        load_state(model, state["learner"], "learner")
    bcfg = cfg.get("babbling", {})
    if state is not None and "explore_gain" not in bcfg:      # a checkpoint from before issue 24 ran without it
        bcfg = {**bcfg, "explore_gain": 1.0}
    params = C.build_params(bcfg)
    plant, model, goals = plant.to(device), model.to(device), goals.to(device)
    loop_state = state["loop"] if state is not None else {}
    loop = make_loop(plant, join(model, coords), goals, params, seed=int(loop_state.get("seed", run["seed"])),
                     trials=loop_state.get("trial_ids"))
    if state is not None:
        loop.load_state_dict(loop_state)
    return Run(cfg, plant, goals, model, loop.learner, loop)


def state_of(loop) -> dict:
    """The states that make a loop built from its spec continue exactly: plant, model and loop state dicts."""
    return {"plant": loop.plant.state_dict(), "learner": split(loop.learner)[0].state_dict(), "loop": loop.state_dict()}


def spec_of(loop, config: dict | None = None) -> dict:
    """The resolved spec of a built loop: its plant's section, its goals as points, its model's record, the
    loop's parameters and coordinates, and the run settings (name, description and sizes from `config`)."""
    config = config or {}
    model, coords = split(loop.learner)
    params = {k: v for k, v in loop.params.as_dict().items() if v is not None}
    run = {**C.run_settings(config), "trials": loop.trials, "seed": loop.rng.seed,
           "dtype": str(loop.plant.home.dtype).replace("torch.", "")}
    spec = {k: config[k] for k in ("name", "description") if k in config}
    return {**spec, "plant": section_of(loop.plant), "goals": {"points": loop.goals.detach().cpu().tolist()},
            "learner": record(model), "babbling": {**params, "coords": coords}, "run": run}
