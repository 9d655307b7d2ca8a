"""The training progress bar counts each way episodes end, a task's own ends included."""

from __future__ import annotations

from pomsrl.agents.episode import EpisodeStats
from pomsrl.agents.training import TrainingProgress


def _row(episode: int, ended_by: str) -> dict:
    stats = EpisodeStats(episode)
    stats.record(1.0, 0.5, False, ended_by)
    return stats.row()


def test_a_task_run_shows_its_own_ends_and_a_car_run_its_collisions():
    with TrainingProgress(total=100, initial=0, enabled=True) as progress:
        progress.advanced(30, [_row(0, "pole_fell"), _row(1, "pole_fell"), _row(2, "time_limit")], 3)
        assert "pole_fell=2" in progress.bar.postfix
        assert "ok=1" in progress.bar.postfix
        progress.advanced(30, [_row(3, "collision_front"), _row(4, "collision_rear"), _row(5, "off_road")], 6)
        postfix = progress.bar.postfix
    assert "coll=2" in postfix and "off=1" in postfix and "pole_fell=2" in postfix and "ep=6" in postfix
    assert progress.done == 60
