"""FIFO segment replay of sample-efficient V-MPO (thesis 003 §4.5, Algorithm 2)."""

from __future__ import annotations

import numpy as np
import pytest

from taskrl.data.segment_replay import SegmentReplay
from taskrl.errors import TaskRLError

T = 4
FIELDS = {"obs": ((2,), np.float32), "rewards": ((), np.float32), "task": ((), np.int32)}


def segments(ids) -> dict[str, np.ndarray]:
    """Segments tagged by id: rewards[i, t] = id + t / 10, obs = (id, t), task = id."""
    ids = np.asarray(ids)
    t = np.arange(T)
    return {
        "obs": np.stack(np.broadcast_arrays(ids[:, None], t[None]), -1).astype(np.float32),
        "rewards": (ids[:, None] + t[None] / 10).astype(np.float32),
        "task": np.repeat(ids[:, None], T, 1).astype(np.int32),
    }


def stored_ids(buf: SegmentReplay) -> list[int]:
    return buf.gather(buf.chronological_indices())["task"][:, 0].tolist()


def test_default_capacity_is_batch_times_t_target():
    buf = SegmentReplay(FIELDS, T, batch_size=8, t_target=5)
    assert buf.capacity == 40 and len(buf) == 0
    assert buf.data["obs"].shape == (40, T, 2) and buf.data["rewards"].shape == (40, T)
    assert SegmentReplay(FIELDS, T, capacity=3).capacity == 3


def test_fifo_order_and_capacity():
    buf = SegmentReplay(FIELDS, T, batch_size=2, t_target=3)  # capacity 6
    buf.add(segments([0, 1, 2]))
    buf.add(segments([3, 4]))
    assert stored_ids(buf) == [0, 1, 2, 3, 4]
    buf.add(segments([5, 6, 7]))  # overwrites the two oldest
    assert len(buf) == 6 and stored_ids(buf) == [2, 3, 4, 5, 6, 7]
    latest = buf.latest(2)
    assert latest["task"][:, 0].tolist() == [6, 7]
    np.testing.assert_allclose(latest["rewards"][1], 7 + np.arange(T) / 10, rtol=1e-6)
    buf.add(segments(list(range(10, 19))))  # more than capacity at once: newest 6 survive
    assert stored_ids(buf) == [13, 14, 15, 16, 17, 18]
    assert buf.added == 17


def test_add_checks_shapes():
    buf = SegmentReplay(FIELDS, T, capacity=4)
    bad = segments([0])
    bad["rewards"] = bad["rewards"][:, :2]
    with pytest.raises(TaskRLError, match="rewards"):
        buf.add(bad)
    with pytest.raises(TaskRLError, match="lack"):
        buf.add({"obs": segments([0])["obs"]})


def test_sample_only_stored_segments_seeded():
    buf = SegmentReplay(FIELDS, T, capacity=5)
    buf.add(segments(range(8)))  # holds 3..7
    batch = buf.sample(np.random.default_rng(0), 4)
    ids = batch["task"][:, 0]
    assert batch["obs"].shape == (4, T, 2)
    assert set(ids.tolist()) <= {3, 4, 5, 6, 7} and len(set(ids.tolist())) == 4  # distinct
    # every sampled segment is intact (all fields from the same slot)
    np.testing.assert_allclose(batch["rewards"], ids[:, None] + np.arange(T) / 10, rtol=1e-6)
    np.testing.assert_array_equal(batch["obs"][..., 0], np.repeat(ids[:, None], T, 1))
    again = buf.sample(np.random.default_rng(0), 4)
    np.testing.assert_array_equal(again["task"], batch["task"])
    with pytest.raises(TaskRLError):
        buf.sample(np.random.default_rng(0), 6)
    assert buf.sample(np.random.default_rng(0), 6, replace=True)["task"].shape == (6, T)


def test_replay_ratio_bookkeeping():
    rng = np.random.default_rng(1)
    buf = SegmentReplay(FIELDS, T, batch_size=4, t_target=10, replay_ratio=4.0)
    assert buf.replay_ratio == 0.0 and buf.batches_due() == 0
    buf.add(segments(range(4)))  # 4 added → 16 may be sampled → 4 batches of 4
    assert buf.batches_due() == 4
    for _ in range(buf.batches_due()):
        buf.sample(rng)
    assert buf.sampled == 16 and buf.replay_ratio == 4.0 and buf.batches_due() == 0
    buf.add(segments(range(4, 6)))  # 6 added → 24 allowed, 16 used → 2 batches
    assert buf.batches_due() == 2 and buf.batches_due(batch_size=3) == 2
    buf.sample(rng)
    assert buf.replay_ratio == pytest.approx(20 / 6)

    plain = SegmentReplay(FIELDS, T, batch_size=4, t_target=10, replay_ratio=1.0)
    for step in range(3):  # Algorithm 1: one fresh batch per learner step, ratio 1
        plain.add(segments(range(4 * step, 4 * step + 4)))
        assert plain.batches_due() == 1
        assert plain.latest()["task"][:, 0].tolist() == list(range(4 * step, 4 * step + 4))
        assert plain.batches_due() == 0
    assert plain.replay_ratio == 1.0


def test_state_dict_round_trip():
    rng = np.random.default_rng(2)
    buf = SegmentReplay(FIELDS, T, capacity=5, replay_ratio=2.0)
    buf.add(segments(range(7)))
    buf.sample(rng, 3)
    state = buf.state_dict()
    assert all(isinstance(v, np.ndarray | np.generic) for v in state.values())
    restored = SegmentReplay(FIELDS, T, capacity=5, replay_ratio=2.0)
    restored.load_state_dict({k: np.array(v) for k, v in state.items()})
    for k in ("size", "pos", "added", "sampled"):
        assert getattr(restored, k) == getattr(buf, k)
    assert stored_ids(restored) == stored_ids(buf) == [2, 3, 4, 5, 6]
    for name in FIELDS:
        np.testing.assert_array_equal(restored.data[name], buf.data[name])
    np.testing.assert_array_equal(
        restored.sample(np.random.default_rng(3), 2)["task"],
        buf.sample(np.random.default_rng(3), 2)["task"],
    )
    restored.add(segments([9]))
    assert stored_ids(restored) == [3, 4, 5, 6, 9]
    with pytest.raises(TaskRLError, match="shape"):
        SegmentReplay(FIELDS, T, capacity=4).load_state_dict(state)
