"""Each setting is defined once and reaches what uses it (issue "One composable core", item 5).

Every field of every config class is read by the trainer, the agent it builds or the run
layer while a tiny run of that algorithm trains, evaluates and checkpoints: a recording
subclass of the config notes each field read, except the reads of the config's own
bookkeeping (``to_dict``, ``validate``, ``dataclasses.replace``). A field nobody reads is a
setting that silently does nothing. The agents' hyperparameter objects must also equal the
config's values (``section``)."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import pytest

from taskrl.config import CONFIG_TYPES, GHConfig, RunConfig
from taskrl.presets import get_preset
from taskrl.run import Run
from taskrl.tasks.registry import with_env_option

BOOKKEEPING = {"to_dict", "validate", "_check_positive", "__repr__", "__eq__", "__hash__"}
NOT_SETTINGS = {"preset", "algo"}
"""``preset`` names the preset a config came from; ``algo`` picks the config class itself."""


def recording(cfg: RunConfig) -> tuple[RunConfig, set[str]]:
    """A copy of ``cfg`` whose class records every field read outside the bookkeeping."""
    names = {f.name for f in fields(cfg)}
    seen: set[str] = set()
    base = type(cfg)

    def __getattribute__(self: Any, name: str) -> Any:
        if name in names:
            code = sys._getframe(1).f_code
            if code.co_name.startswith("<"):  # a comprehension: judge the function around it
                code = sys._getframe(2).f_code
            if not (code.co_name in BOOKKEEPING and code.co_filename.endswith("config.py")) \
                    and code.co_filename != dataclasses.__file__:
                seen.add(name)
        return object.__getattribute__(self, name)

    rec_cls = type(f"Recording{base.__name__}", (base,), {"__getattribute__": __getattribute__})
    return rec_cls(**{n: object.__getattribute__(cfg, n) for n in names}), seen


def _train(cfg: RunConfig, run_dir: Path) -> tuple[set[str], Any]:
    rec, seen = recording(cfg.validate())
    run = Run.create(rec, run_dir)
    run.train(progress=False)
    return seen, run.trainer


def _hindsight(agent: str) -> GHConfig:
    return GHConfig(env="PointReacher", agent=agent, relabeler="air", hidden=(16, 16),
                    n_candidates=8, cache_size=4, updates_per_loop=2, batch_size=16,
                    replay_size=500, warmup_steps=20, total_steps=60, eval_every=40,
                    checkpoint_every=40)


def _on_policy(preset: str, **kw: Any) -> RunConfig:
    cfg = get_preset(preset)
    env = cfg.env.split(":")[0] + ":max_episode_steps=30"
    repeat = kw.get("action_repeat", 1)
    return replace(cfg, env=env, n_envs=2, rollout_length=8, n_epochs=2, n_minibatches=2,
                   total_steps=32 * repeat, eval_every=16 * repeat,
                   checkpoint_every=16 * repeat, eval_episodes=1, **kw)


def _hiro(agent: str, preset: str) -> RunConfig:
    cfg = get_preset(preset)
    env = cfg.env.replace("max_episode_steps=500", "max_episode_steps=30")
    return replace(cfg, env=env, agent=agent, hidden=(16,), steps_per_loop=8,
                   updates_per_loop=10, batch_size=8, replay_size=200, warmup_steps=8,
                   total_steps=32, eval_every=16, checkpoint_every=16, eval_episodes=1)


CASES: dict[str, list[Any]] = {
    "hindsight": [lambda: _hindsight("sac"), lambda: _hindsight("td3")],
    "ppo": [lambda: _on_policy("ppo-snakegather-quick", action_repeat=2)],
    "hippo": [lambda: _on_policy("hippo-snakegather-quick"),
              lambda: replace(_on_policy("mlsh-snakegather-quick"), mlsh_period=2,
                              mlsh_warmup=1)],
    "diayn": [lambda: _on_policy("diayn-snakegather-quick", disc_updates=2, disc_batch_size=4),
              lambda: replace(_on_policy("snn-snakegather-quick"), env="SnakeGather:walls=false,"
                              "n_apples=0,n_bombs=0,max_episode_steps=30,com_obs=true")],
    "option_critic": [lambda: replace(_on_policy("oc-snakegather-quick"), n_options=2)],
    "hiro": [lambda: _hiro("td3", "hiro-snakegather-quick"),
             lambda: _hiro("sac", "hiro-noxy-snakegather-quick")],
    "vmpo": [lambda: replace(get_preset("vmpo-cue-gtrxl"), env="CueRecall:3", d_model=16,
                             core_layers=1, num_heads=2, memory_len=4, n_envs=4,
                             segment_length=4, batch_size=4, eval_episodes=1, total_steps=32,
                             eval_every=16, checkpoint_every=16, concurrent_learner=True)],
}
ONLY_ON_INSTRUCTION_ENVS = {"bind_tasks", "eval_test_split", "eval_deterministic"}
"""V-MPO settings of the Meta-World protocol, read only on instruction envs (checked by the
slow case below)."""


def test_every_algorithm_has_a_case() -> None:
    assert set(CASES) == set(CONFIG_TYPES)


@pytest.mark.parametrize("algo", [  # the three whose walks take 30-40 s: slow
    pytest.param(a, marks=pytest.mark.slow) if a in ("diayn", "hiro", "vmpo") else a
    for a in sorted(CASES)])
def test_every_config_field_is_read_by_what_trains(tmp_path, algo: str) -> None:
    read: set[str] = set()
    for i, make in enumerate(CASES[algo]):
        seen, trainer = _train(make(), tmp_path / f"run{i}")
        read |= seen
        hp = getattr(trainer.agent, "hp", None)
        if dataclasses.is_dataclass(hp):  # the agent got the config's values, field by field
            cfg = trainer.config
            for f in fields(hp):
                if hasattr(cfg, f.name):
                    assert getattr(hp, f.name) == getattr(cfg, f.name), f.name
    expected = {f.name for f in fields(CONFIG_TYPES[algo])} - NOT_SETTINGS
    if algo == "vmpo":
        expected -= ONLY_ON_INSTRUCTION_ENVS
    assert expected - read == set(), f"{algo} config fields nothing reads"


@pytest.mark.slow
def test_instruction_episode_fields_are_read(tmp_path) -> None:
    # The network and batch of tests/agents/test_instruction_trainer.py's `tiny` (a 1-layer
    # GTrXL of width 16, segments of 16, batches of 2), so the session's compilation cache
    # holds its learner step; 10 envs for bind_tasks (one per ML10 train class).
    cfg = get_preset("ml10-rewards-quick")
    env = with_env_option(with_env_option(cfg.env, "n_trials", 1), "demo_every", 25)
    cfg = replace(cfg, env=env, d_model=16, core_layers=1, num_heads=2, memory_len=8,
                  n_envs=10, segment_length=16, batch_size=2, t_target=2, total_steps=160,
                  eval_every=160, checkpoint_every=160, eval_episodes=1, bind_tasks=True)
    seen, _ = _train(cfg, tmp_path / "ml10")
    assert ONLY_ON_INSTRUCTION_ENVS <= seen
