"""ML1 / ML10 / ML45 train and test splits of Meta-World 3.x, one env object per task class
(thesis 003, §5.2 and appendix C).

ML1 (``load_benchmark("ML1", seed, task_class="reach-v3")``) is one class with hidden goals: 50
train goals and 50 other test goals of the same class, one task id; its lists are built on
first use (≈ 1 s) and cached like the others.

* **Splits.** :func:`load_benchmark` wraps ``metaworld.ML10(seed)`` / ``metaworld.ML45(seed)``:
  per split the task classes (ordered as Meta-World lists them) and the ``Task`` objects, 50
  goals per class. Building a benchmark resets every class 50 times (≈ 8 s for ML10, ≈ 27 s
  for ML45 on the project machine), so benchmarks are cached per ``(name, seed)`` in-process,
  and the task lists on disk (:func:`tasks_cache_path`: JSON of each ``Task``'s class name
  and data bytes, keyed by benchmark, seed and Meta-World version; written atomically; a file
  that does not read back is rebuilt). The task data is what ``metaworld.ML10(seed)`` made.
  The lists of seed 0 ship with taskrl (:func:`shipped_tasks_path`, gzipped, written by
  ``python -m taskrl.tasks.metaworld.ship_task_lists`` for the Meta-World version in use), so a
  first ML10 / ML45 run on a new machine does not build them; a test checks that they are the
  ones Meta-World builds.
* **Task ids.** :attr:`MetaWorldBenchmark.task_names` lists train classes, then test classes;
  a class's index there is its stable task id (used only by PopArt, §2.4 / §5.2.2), and
  ``num_tasks`` is that list's length (15 for ML10, 50 for ML45). Ids do not depend on the
  split an env samples from, so a train-task PopArt head never collides with a test task.
* **Trial env** (:meth:`MetaWorldBenchmark.trial_env`): one instance of the class per task
  class, reused across episodes; ``env.set_task(task)`` per episode fixes the goal and the
  object start (Meta-World freezes ``_last_rand_vec`` to the task's ``rand_vec``, so
  ``reset`` is deterministic given the task). The ML tasks carry ``partially_observable=True``:
  the three goal entries ``obs[36:39]`` are zeros, as in the thesis's trials.
* **Goal-observable copy** (:meth:`MetaWorldBenchmark.demo_env`): a second instance of the same
  class, given the *same* task with only ``partially_observable`` switched to ``False`` (the
  task data is a pickled dict ``{rand_vec, env_cls, partially_observable}``). Same class and
  same ``rand_vec`` → same object start and goal, and ``obs[36:39]`` shows the goal, which the
  scripted policies need (docs/originals.md, "Meta-World today"). This is what
  ``metaworld.ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE`` does (``_partially_observable = False``)
  minus its own random goal at construction; using the benchmark class keeps
  ``set_task``'s class check happy.
"""

from __future__ import annotations

import base64
import functools
import gzip
import json
import pickle
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from taskrl.atomic import write_atomic
from taskrl.errors import TaskRLError

__all__ = [
    "BENCHMARKS",
    "GOAL_SLICE",
    "MetaWorldBenchmark",
    "goal_observable_task",
    "load_benchmark",
    "shipped_tasks_path",
    "task_rand_vec",
    "tasks_cache_path",
]

BENCHMARKS = ("ML1", "ML10", "ML45")
GOAL_SLICE = slice(36, 39)
"""The goal entries of a Meta-World observation (zeros when the goal is hidden)."""

Split = Literal["train", "test"]


def _task_data(task: Any) -> dict[str, Any]:
    return pickle.loads(task.data)


def task_rand_vec(task: Any) -> np.ndarray:
    """The task's frozen ``rand_vec`` (object start and goal, class-specific layout)."""
    return np.asarray(_task_data(task)["rand_vec"], dtype=np.float64)


def goal_observable_task(task: Any) -> Any:
    """The same task (class, ``rand_vec``) with the goal observable (thesis 003, §4.4)."""
    from metaworld.types import Task

    data = _task_data(task)
    data["partially_observable"] = False
    return Task(env_name=task.env_name, data=pickle.dumps(data))


@dataclass
class MetaWorldBenchmark:
    """ML10 or ML45 with lazily built trial and demonstration envs (one per task class).

    ``tasks[split][name]`` are the ``metaworld.types.Task`` objects (goals) of one class.
    """

    name: str
    seed: int
    classes: dict[Split, list[str]]
    tasks: dict[Split, dict[str, list[Any]]]
    env_classes: dict[str, type]
    _trial_envs: dict[str, Any] = field(default_factory=dict, repr=False)
    _demo_envs: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def task_names(self) -> list[str]:
        """Train classes, then test classes (each once: ML1's one class is in both); the index
        is the stable task id (PopArt)."""
        return list(dict.fromkeys([*self.classes["train"], *self.classes["test"]]))

    @property
    def num_tasks(self) -> int:
        return len(self.task_names)

    def task_id(self, task_name: str) -> int:
        try:
            return self.task_names.index(task_name)
        except ValueError:
            raise TaskRLError(
                f"{task_name!r} is not a task of {self.name}; tasks: {', '.join(self.task_names)}"
            ) from None

    def split_classes(self, split: str) -> list[str]:
        if split not in ("train", "test"):
            raise TaskRLError(f"split must be 'train' or 'test', got {split!r}")
        return self.classes[split]  # type: ignore[index]

    def _split_of(self, task_name: str) -> Split:
        return "train" if task_name in self.classes["train"] else "test"

    def trial_env(self, task_name: str) -> Any:
        """The goal-hidden env of one class (built on first use, then reused)."""
        env = self._trial_envs.get(task_name)
        if env is None:
            self.task_id(task_name)
            env = self.env_classes[task_name]()
            env.set_task(self.tasks[self._split_of(task_name)][task_name][0])
            self._trial_envs[task_name] = env
        return env

    def demo_env(self, task_name: str) -> Any:
        """The goal-observable copy of one class, for scripted demonstrations (§4.4)."""
        env = self._demo_envs.get(task_name)
        if env is None:
            self.task_id(task_name)
            env = self.env_classes[task_name]()
            env.set_task(goal_observable_task(self.tasks[self._split_of(task_name)][task_name][0]))
            self._demo_envs[task_name] = env
        return env

    def close(self) -> None:
        for env in [*self._trial_envs.values(), *self._demo_envs.values()]:
            env.close()
        self._trial_envs.clear()
        self._demo_envs.clear()


def _group(tasks: Sequence[Any], names: Sequence[str]) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {n: [] for n in names}
    for task in tasks:
        out[task.env_name].append(task)
    return out


@dataclass(frozen=True)
class _Built:
    """What :func:`load_benchmark` reads from a ``metaworld.ML10`` / ``ML45`` object."""

    train_classes: dict[str, Any]
    test_classes: dict[str, Any]
    train_tasks: list[Any]
    test_tasks: list[Any]


def _tasks_file_name(name: str, seed: int) -> str:
    from importlib.metadata import version

    return f"{name}-seed{seed}-metaworld{version('metaworld')}.json"


def tasks_cache_path(name: str, seed: int) -> Path:
    """Where the task lists of ``name`` / ``seed`` are kept: ``<taskrl cache dir>/metaworld/``
    (``$TASKRL_CACHE_DIR``, else ``$XDG_CACHE_HOME/taskrl``, else ``~/.cache/taskrl``)."""
    from taskrl.tasks.metaworld.encoders import default_cache_dir

    return default_cache_dir() / "metaworld" / _tasks_file_name(name, seed)


SHIPPED_TASKS_DIR = Path(__file__).parent / "task_lists"


def shipped_tasks_path(name: str, seed: int) -> Path:
    """The task lists of ``name`` / ``seed`` that ship with taskrl (gzipped JSON in
    ``taskrl/tasks/metaworld/task_lists/``; seed 0 of ML10 and ML45, for the Meta-World version
    they were built with — another version's name is not there, and its lists are built)."""
    return SHIPPED_TASKS_DIR / (_tasks_file_name(name, seed) + ".gz")


def _read_tasks(path: Path) -> dict[str, list[Any]] | None:
    """The task lists in ``path`` (JSON, or gzipped JSON for a ``.gz`` name); ``None`` when the
    file is missing or does not read back as task lists."""
    import metaworld

    try:
        text = (gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz"
                else path.read_text())
        raw = json.loads(text)
        return {split: [metaworld.Task(env_name=t["env_name"],
                                       data=base64.b64decode(t["data"]))
                        for t in raw[split]] for split in ("train", "test")}
    except (OSError, ValueError, KeyError, TypeError, EOFError):
        return None


def _tasks_json(tasks: dict[str, list[Any]]) -> str:
    return json.dumps({split: [{"env_name": t.env_name,
                                "data": base64.b64encode(t.data).decode()} for t in ts]
                       for split, ts in tasks.items()})


def _write_tasks(path: Path, tasks: dict[str, list[Any]]) -> None:
    try:
        write_atomic(path, _tasks_json(tasks))  # a reader sees the old file or the new one
    except OSError:
        pass  # a read-only cache dir costs the rebuild next time, nothing else


def _build_tasks(name: str, seed: int, task_class: str | None = None) -> dict[str, list[Any]]:
    """What ``metaworld.ML10(seed)`` / ``metaworld.ML45(seed)`` / ``metaworld.ML1(task_class,
    seed)`` builds (the slow path)."""
    import metaworld

    mw = (metaworld.ML1(task_class, seed=seed) if name == "ML1"
          else getattr(metaworld, name)(seed=seed))
    return {"train": list(mw.train_tasks), "test": list(mw.test_tasks)}


def write_shipped_task_lists(seeds: Sequence[int] = (0,)) -> list[Path]:
    """Build the task lists of ML10 and ML45 for ``seeds`` with the installed Meta-World and
    write them where :func:`shipped_tasks_path` reads them (run after a Meta-World upgrade)."""
    written = []
    for name in BENCHMARKS:
        for seed in seeds:
            path = shipped_tasks_path(name, int(seed))
            path.parent.mkdir(parents=True, exist_ok=True)
            # mtime=0: the same lists give the same bytes
            path.write_bytes(gzip.compress(_tasks_json(_build_tasks(name, int(seed))).encode(),
                                           compresslevel=9, mtime=0))
            written.append(path)
    return written


@functools.lru_cache(maxsize=8)
def _metaworld_benchmark(name: str, seed: int, task_class: str | None = None) -> _Built:
    from metaworld import env_dict

    if name == "ML1":
        one = {task_class: env_dict.ALL_V3_ENVIRONMENTS[task_class]}
        split_classes = {"train": one, "test": one}
        key = f"ML1-{task_class}"
    else:
        split_classes, key = getattr(env_dict, f"{name}_V3"), name
    path = tasks_cache_path(key, seed)
    tasks = _read_tasks(path) or _read_tasks(shipped_tasks_path(key, seed))
    if tasks is None:
        tasks = _build_tasks(name, seed, task_class)
        _write_tasks(path, tasks)
    return _Built(dict(split_classes["train"]), dict(split_classes["test"]), tasks["train"],
                  tasks["test"])


def load_benchmark(name: str = "ML10", seed: int = 0,
                   task_class: str | None = None) -> MetaWorldBenchmark:
    """ML10 / ML45 from Meta-World with goals drawn from ``seed`` (thesis 003, §5.2.1, §5.2.3),
    or ML1 of ``task_class`` (one class, hidden goals: train and test goals differ).

    The Meta-World benchmark object (the expensive part) is cached per ``(name, seed)``; each
    call returns a new :class:`MetaWorldBenchmark` with its own env instances, so two
    instruction envs never share a MuJoCo model.
    """
    if name not in BENCHMARKS:
        raise TaskRLError(f"unknown Meta-World benchmark {name!r}; choose from {BENCHMARKS}")
    if name == "ML1":
        from metaworld import env_dict

        valid = list(env_dict.ALL_V3_ENVIRONMENTS)
        if task_class not in valid:
            raise TaskRLError(f"ML1 needs task=CLASS, one of Meta-World's classes (e.g. "
                              f"ML1:task=reach-v3), got {task_class!r}; classes: "
                              f"{', '.join(valid)}")
    mw = _metaworld_benchmark(name, int(seed), task_class if name == "ML1" else None)
    classes: dict[Split, list[str]] = {
        "train": list(mw.train_classes),
        "test": list(mw.test_classes),
    }
    return MetaWorldBenchmark(
        name=name,
        seed=int(seed),
        classes=classes,
        tasks={
            "train": _group(mw.train_tasks, classes["train"]),
            "test": _group(mw.test_tasks, classes["test"]),
        },
        env_classes={**dict(mw.train_classes), **dict(mw.test_classes)},
    )
