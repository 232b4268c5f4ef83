"""Language instructions for Meta-World (thesis 003, §4.3 and appendix D).

At the start of every instruction phase one sentence is drawn uniformly from the task's list
(§4.3) and shown one word per step. Every word is a word vector except the token ``goal_pos``,
whose row is the task's 3-d goal position padded with zeros to the word-vector size
(appendix D: "concatenating the 3D goal position in the current task with zeros").

The sentences below are appendix D's, verbatim, with the task names moved from ``-v1`` to the
Meta-World v3 names. Appendix D has 46 tasks; the four it lacks (``bin-picking``,
``lever-pull``, ``peg-insert-side``, ``sweep``) got sentences written here in the same style,
marked ``# added``. ``stick-pull`` is kept as printed although its sentences repeat
``stick-push``'s "push" ones.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from taskrl.errors import TaskRLError


@runtime_checkable
class WordEncoder(Protocol):
    """Maps words to fixed vectors (thesis 003, §4.3): ``encode(words) -> (n, dim)`` float32."""

    name: str
    dim: int

    def encode(self, words: Sequence[str]) -> np.ndarray:
        """Vectors of ``words``, one row each: ``(len(words), dim)`` float32."""
        ...


GOAL_TOKEN = "goal_pos"
"""The token whose row carries the goal position instead of a word vector (appendix D)."""

GOAL_DIM = 3
"""Size of the goal position written into the ``goal_pos`` row."""

INSTRUCTIONS: dict[str, tuple[str, ...]] = {
    "reach-v3": ("reach to goal_pos", "reach goal_pos"),
    "push-v3": (
        "push goal_pos",
        "push to goal_pos",
        "push object to goal_pos",
        "push block to goal_pos",
    ),
    "pick-place-v3": ("pick and place at goal_pos", "pick object and place at goal_pos"),
    "door-open-v3": ("pull goal_pos", "open door", "pull to goal_pos"),
    "drawer-open-v3": ("pull goal_pos", "pull to goal_pos", "pull back to goal_pos"),
    "drawer-close-v3": ("push goal_pos", "push to goal_pos", "push forward to goal_pos"),
    "button-press-topdown-v3": (
        "push object down to goal_pos",
        "press button",
        "press down",
        "press button down",
    ),
    "window-open-v3": (
        "push right to goal_pos",
        "push object right",
        "slide object left",
        "open window",
    ),
    "window-close-v3": (
        "push left to goal_pos",
        "push object left",
        "slide object right",
        "close window",
    ),
    "door-close-v3": ("push to goal_pos", "close door", "push from left"),
    "reach-wall-v3": ("reach over obstacle to goal_pos", "reach goal_pos", "reach to goal_pos"),
    "pick-place-wall-v3": ("pick object and place at goal_pos", "pick and place at goal_pos"),
    "push-wall-v3": (
        "push object around obstacle to goal_pos",
        "push to goal_pos",
        "push object to goal_pos",
    ),
    "button-press-v3": ("press forward", "press button forward", "push to goal_pos"),
    "button-press-topdown-wall-v3": (
        "press behind obstacle",
        "press down to goal_pos",
        "press down",
    ),
    "button-press-wall-v3": (
        "press button behind obstacle",
        "press forward",
        "press forward to goal_pos",
    ),
    "peg-unplug-side-v3": (
        "pull object to right",
        "pull object to goal_pos",
        "pick object and pull to right",
    ),
    "disassemble-v3": (
        "pick and pull up",
        "pick and place at goal_pos",
        "pick and put down at goal_pos",
    ),
    "hammer-v3": (
        "push to goal_pos with object",
        "push to goal_pos with hammer",
        "use object to push to goal_pos",
    ),
    "plate-slide-v3": ("push to goal_pos", "push plate to goal_pos", "push forward to goal_pos"),
    "plate-slide-side-v3": (
        "push left to goal_pos",
        "push plate left to goal_pos",
        "slide left to goal_pos",
    ),
    "plate-slide-back-v3": (
        "push back to goal_pos",
        "push plate back to goal_pos",
        "slide back to goal_pos",
    ),
    "plate-slide-back-side-v3": (
        "push right to goal_pos",
        "push plate right to goal_pos",
        "slide right to goal_pos",
    ),
    "handle-press-v3": (
        "push down",
        "press down",
        "push down to goal_pos",
        "press down to goal_pos",
    ),
    "handle-pull-v3": ("pull up", "push up", "push up to goal_pos", "pull up to goal_pos"),
    "handle-press-side-v3": (
        "push down",
        "press down",
        "push down to goal_pos",
        "press down to goal_pos",
    ),
    "handle-pull-side-v3": ("pull up", "push up", "push up to goal_pos", "pull up to goal_pos"),
    "stick-push-v3": (
        "push with object to goal_pos",
        "use stick to push to goal_pos",
        "push with stick to goal_pos",
    ),
    # As printed in appendix D (the same sentences as stick-push).
    "stick-pull-v3": (
        "push with object to goal_pos",
        "use stick to push to goal_pos",
        "push with stick to goal_pos",
    ),
    "basketball-v3": (
        "pick and place at goal_pos",
        "pick ball and place at goal_pos",
        "pick ball and place at goal_pos from the top",
    ),
    "soccer-v3": (
        "push to goal_pos",
        "push ball to goal_pos",
        "place object at goal_pos",
        "place ball at goal_pos",
    ),
    "faucet-open-v3": (
        "open faucet",
        "push to goal_pos",
        "push right",
        "push from left to right",
        "turn object from left to right",
        "turn to goal_pos",
    ),
    "faucet-close-v3": (
        "close faucet",
        "push to goal_pos",
        "push left",
        "push from right to left",
        "turn object from right to left",
        "turn to goal_pos",
    ),
    "coffee-push-v3": (
        "push object to goal_pos",
        "push cup to goal_pos",
        "push object forward to goal_pos",
    ),
    "coffee-pull-v3": ("place object away", "pick and place at goal_pos", "place cup away"),
    "coffee-button-v3": ("push forward", "press button", "press coffee button"),
    "sweep-into-v3": (
        "sweep into hole",
        "push to goal_pos",
        "push block to goal_pos",
        "push block into hole",
    ),
    "pick-out-of-hole-v3": (
        "pick object",
        "pick object out of hole",
        "pick and place at goal_pos",
    ),
    "assembly-v3": (
        "pick and place at goal_pos",
        "assemble",
        "pick object and place down at goal_pos",
    ),
    "shelf-place-v3": (
        "pick and place at goal_pos",
        "place on shelf at goal_pos",
        "pick object and place on shelf at goal_pos",
    ),
    "push-back-v3": (
        "push back to goal_pos",
        "push to goal_pos",
        "push block to goal_pos",
        "push block back to goal_pos",
    ),
    "dial-turn-v3": ("turn object", "dial turn", "rotate object"),
    "box-close-v3": ("pick object and place at goal_pos", "pick and place at goal_pos"),
    "hand-insert-v3": (
        "sweep object to goal_pos",
        "pick object and place at goal_pos",
        "push object to goal_pos",
        "push block to goal_pos",
    ),
    "door-lock-v3": ("push object down to goal_pos", "turn object down to goal_pos"),
    "door-unlock-v3": ("push object to goal_pos", "turn object to goal_pos"),
    # added: not in appendix D (ML45 test task; pick a puck and drop it in the other bin).
    "bin-picking-v3": (
        "pick and place at goal_pos",
        "pick object and place at goal_pos",
        "pick object and place in bin",
        "move object to other bin",
    ),
    # added: not in appendix D (ML10 test task; push the lever up from below).
    "lever-pull-v3": (
        "pull lever up",
        "push up to goal_pos",
        "push lever up to goal_pos",
        "lift lever",
    ),
    # added: not in appendix D (ML45 train task; insert the peg sideways into the hole).
    "peg-insert-side-v3": (
        "insert peg into hole",
        "pick object and insert at goal_pos",
        "pick and place at goal_pos",
        "push peg into hole",
    ),
    # added: not in appendix D (ML45 train task; sweep the puck off the table edge).
    "sweep-v3": (
        "sweep to goal_pos",
        "push block to goal_pos",
        "sweep object off table",
        "push object right to goal_pos",
    ),
}
"""Instruction sentences per Meta-World v3 task (thesis 003, appendix D; four ``# added``)."""

_TOKEN_RE = re.compile(rf"{GOAL_TOKEN}|[a-z0-9]+|[^\sa-z0-9]")


def tokenize(sentence: str) -> list[str]:
    """Split a sentence into lowercase words, one per instruction step (thesis 003, §4.3).

    Letters and digits form words; every other non-space character is its own token; the
    token ``goal_pos`` stays whole. ``tokenize("Push block, to goal_pos!")`` is
    ``["push", "block", ",", "to", "goal_pos", "!"]``.
    """
    return _TOKEN_RE.findall(sentence.lower())


def _check_task(task_name: str) -> tuple[str, ...]:
    try:
        return INSTRUCTIONS[task_name]
    except KeyError:
        valid = ", ".join(sorted(INSTRUCTIONS))
        raise TaskRLError(
            f"no language instructions for task {task_name!r}; valid tasks: {valid}"
        ) from None


def instruction_words(task_name: str, rng: np.random.Generator) -> list[str]:
    """Draw one of the task's sentences uniformly and tokenise it (thesis 003, §4.3).

    ``task_name`` is a Meta-World v3 name such as ``"reach-v3"``; an unknown name raises a
    ``TaskRLError`` that lists the valid ones.
    """
    sentences = _check_task(task_name)
    return tokenize(sentences[int(rng.integers(len(sentences)))])


def instruction_vocabulary() -> tuple[str, ...]:
    """Every distinct word of ``INSTRUCTIONS`` except ``goal_pos``, sorted.

    The encoders precompute (and cache on disk) the vectors of exactly these words.
    """
    words = {w for sentences in INSTRUCTIONS.values() for s in sentences for w in tokenize(s)}
    words.discard(GOAL_TOKEN)
    return tuple(sorted(words))


def encode_instruction(words: list[str], goal_pos: np.ndarray, encoder: WordEncoder) -> np.ndarray:
    """Encode an instruction one row per word: ``(n, encoder.dim)`` float32 (appendix D).

    Rows of ``goal_pos`` tokens hold the goal ``goal_pos: (3,)`` followed by zeros; every other
    row is ``encoder.encode``'s vector for that word.
    """
    goal = np.asarray(goal_pos, dtype=np.float32).reshape(-1)
    if goal.shape != (GOAL_DIM,):
        raise ValueError(f"goal_pos must have shape (3,), got {np.shape(goal_pos)}")
    if encoder.dim < GOAL_DIM:
        raise ValueError(f"encoder dim {encoder.dim} is smaller than the goal ({GOAL_DIM})")
    out = np.zeros((len(words), encoder.dim), dtype=np.float32)
    is_goal = np.array([w == GOAL_TOKEN for w in words], dtype=bool)
    others = [w for w in words if w != GOAL_TOKEN]
    if others:
        out[~is_goal] = encoder.encode(others)
    out[is_goal, :GOAL_DIM] = goal
    return out
