"""A real, tiny algorithm comparison: training processes, resumption, aggregation, report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from docs_blocks import blocks
from folder_holders import start_holder
from tiny_run import tiny_config

from pomsrl.agents.training import TRAINING
from pomsrl.app.experiments.aggregate import smooth, summarise, write_report
from pomsrl.app.experiments.compare import CompareConfig, ExperimentError, _train_command, run_comparison
from pomsrl.folder_claim import CLAIM_NAME, FolderInUseError

TINY = tiny_config(learning_starts=100, checkpoint_every=300, eval_episodes=1)


@pytest.fixture(scope="module")
def comparison(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, CompareConfig, list[str]]:
    root = tmp_path_factory.mktemp("compare")
    config = root / "tiny.toml"
    config.write_text(TINY)
    cfg = CompareConfig(algos=("ddpg", "rrs-sddpg"), seeds=(0, 1), episodes=2, config=str(config), jobs=2)
    messages: list[str] = []
    run_comparison(cfg, root / "out", report=messages.append)
    return root / "out", cfg, messages


def test_every_run_trains_in_its_own_folder(comparison) -> None:
    out, cfg, messages = comparison
    assert messages[0] == "0 runs already finished, 4 to train in " + str(out)
    for algo in cfg.algos:
        for seed in cfg.seeds:
            folder = out / algo / f"seed-{seed}"
            assert (folder / "checkpoint.pt").exists() and (folder / "done.json").exists()
            assert json.loads((folder / "done.json").read_text())["seed"] == seed
    train_config = (out / "train_config.toml").read_text()
    assert "total_steps = 600" in train_config  # 2 episodes x 300 steps


def test_the_references_are_scored_on_the_runs_test_episodes(comparison, tmp_path: Path) -> None:
    from pomsrl.app.cli import main
    from pomsrl.app.experiments.references import REFERENCE_BASELINES

    out, cfg, messages = comparison
    baselines = json.loads((out / "baselines.json").read_text())
    assert set(REFERENCE_BASELINES) <= set(baselines) and baselines["episodes"] == 1
    assert "scoring the oracle baseline on the 1 test episodes" in messages
    # the same episode as `pomsrl evaluate` scores (the tiny config keeps the shipped eval_seed)
    assert main(["evaluate", "--baseline", "idm", "--episodes", "1", "--out", str(tmp_path)]) == 0
    alone = json.loads((tmp_path / "evaluation.json").read_text())["baseline_idm"]
    assert baselines["idm"]["return_mean"] == alone["return_mean"]
    for algo in cfg.algos:
        for seed in cfg.seeds:
            shielded = json.loads((out / algo / f"seed-{seed}" / "shielded_test.json").read_text())
            assert shielded["episodes"] == 1 and shielded["shield_interventions"] >= 0


def test_packs_of_seeds_train_every_run_in_its_own_folder(tmp_path: Path) -> None:
    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    cfg = CompareConfig(
        algos=("ddpg",), seeds=(0, 1, 2), episodes=2, config=str(config), jobs=1, seeds_per_process=2, baselines=()
    )
    messages: list[str] = []
    run_comparison(cfg, tmp_path / "out", report=messages.append)
    assert [m.split("] ", 1)[-1] for m in messages[1:]] == ["ddpg seeds-0-1 finished", "ddpg seed-2 finished"]
    folder = tmp_path / "out" / "ddpg"
    assert (folder / "pack-0-1.pt").is_file() and not (folder / "pack-2.pt").exists()
    tests = [(folder / f"seed-{seed}" / "test.csv").read_text() for seed in cfg.seeds]
    assert all(json.loads((folder / f"seed-{s}" / "done.json").read_text())["seed"] == s for s in cfg.seeds)
    assert len(set(tests)) == 3  # three seeds, three runs


def test_a_second_call_trains_nothing(comparison) -> None:
    out, cfg, _ = comparison
    messages: list[str] = []
    run_comparison(cfg, out, report=messages.append)
    assert messages == ["4 runs already finished, 0 to train in " + str(out)]
    record = json.loads((out / "compare.json").read_text())
    assert record["commits"] == [record["commit"]] and record["executor"] == "local"


def test_a_resumed_sweep_keeps_the_commits_it_ran_at(tmp_path: Path) -> None:
    from pomsrl.app.experiments.compare import write_compare_record

    (tmp_path / "compare.json").write_text(json.dumps({"commit": "0ld", "commits": ["0ld"]}))
    write_compare_record(CompareConfig(algos=("ddpg",)), tmp_path)
    record = json.loads((tmp_path / "compare.json").read_text())
    assert record["commits"][0] == "0ld" and record["commits"][-1] == record["commit"] != "0ld"


def test_report_has_table_tests_conclusion_and_figures(comparison) -> None:
    out, cfg, _ = comparison
    summary = write_report(out, cfg.algos, cfg.seeds)
    assert [row["algo"] for row in summary["rows"]] == ["ddpg", "rrs-sddpg"]
    assert summary["tests"][0]["algo"] == "rrs-sddpg" and 0 < summary["tests"][0]["episodes_p"] <= 1
    report = (out / "report.md").read_text()
    assert "| algo |" in report and "## Conclusion" in report and "RRS-SDDPG becomes stable sooner" in report
    assert (out / "fig8_returns.png").stat().st_size > 0 and (out / "fig_safety.png").stat().st_size > 0


HOLD_S = 120.0
"""Bound of a claim-holding process's life and of the wait for its claim."""


def _only_the_claim_left(folder: Path) -> bool:
    return [path.name for path in folder.iterdir()] == [CLAIM_NAME]


def test_interrupted_runs_resume_and_unstarted_ones_restart(tmp_path: Path) -> None:
    folder = tmp_path / "ddpg" / "seed-3"
    folder.mkdir(parents=True)
    (folder / "metrics.jsonl").write_text("")  # died before its first checkpoint
    command = _train_command(tmp_path / "c.toml", "ddpg", [3], folder.parent)
    assert "--resume" not in command and command[-5:] == ["--seed", "3", "--out", str(folder), "--no-progress"]
    assert _only_the_claim_left(folder)
    (folder / "checkpoint.pt").write_bytes(b"")
    assert _train_command(tmp_path / "c.toml", "ddpg", [3], folder.parent)[-3:] == [
        "--resume",
        str(folder),
        "--no-progress",
    ]


def test_an_unstarted_run_still_held_by_its_training_is_refused_and_kept(tmp_path: Path) -> None:
    folder = tmp_path / "ddpg" / "seed-3"
    (folder / "logs").mkdir(parents=True)
    (folder / "metrics.jsonl").write_text("")  # no checkpoint yet, but its training still writes
    holder = start_holder(folder, TRAINING, then=f"time.sleep({HOLD_S})", within_s=HOLD_S)
    try:
        with pytest.raises(FolderInUseError, match=rf"pid {holder.pid}, {TRAINING}\)"):
            _train_command(tmp_path / "c.toml", "ddpg", [3], folder.parent)
        assert (folder / "metrics.jsonl").exists() and (folder / "logs").is_dir()
    finally:
        holder.kill()
        holder.wait(HOLD_S)
    _train_command(tmp_path / "c.toml", "ddpg", [3], folder.parent)
    assert _only_the_claim_left(folder)


def test_a_checkpoint_committed_by_a_training_on_its_way_out_is_resumed(tmp_path: Path) -> None:
    folder = tmp_path / "ddpg" / "seed-3"
    folder.mkdir(parents=True)
    (folder / "metrics.jsonl").write_text("")
    holder = start_holder(
        folder, TRAINING, then="time.sleep(0.5); (folder / 'checkpoint.pt').write_bytes(b'x')", within_s=HOLD_S
    )
    try:
        command = _train_command(tmp_path / "c.toml", "ddpg", [3], folder.parent)  # waits for the holder
        assert command[-3:] == ["--resume", str(folder), "--no-progress"]
        assert (folder / "checkpoint.pt").read_bytes() == b"x"
    finally:
        holder.kill()
        holder.wait(HOLD_S)


def test_a_pack_resumes_once_committed_and_restarts_all_its_members_before(tmp_path: Path) -> None:
    algo_dir = tmp_path / "ddpg"
    for seed in (1, 2):
        (algo_dir / f"seed-{seed}").mkdir(parents=True)
    command = _train_command(tmp_path / "c.toml", "ddpg", [1, 2], algo_dir)
    assert command[-5:] == ["--seeds", "1,2", "--out", str(algo_dir), "--no-progress"]
    assert _only_the_claim_left(algo_dir / "seed-1") and _only_the_claim_left(algo_dir / "seed-2")
    (algo_dir / "pack-1-2.pt").write_bytes(b"")
    resumed = _train_command(tmp_path / "c.toml", "ddpg", [1, 2], algo_dir)
    assert resumed[-3:] == ["--resume", str(algo_dir / "seed-1"), "--no-progress"]


def test_unknown_algorithm_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ExperimentError, match=r"unknown algorithm\(s\) dqn; valid: ddpg"):
        run_comparison(CompareConfig(algos=("dqn",)), tmp_path)


def test_threshold_and_episodes_to_threshold_on_known_curves() -> None:
    from pomsrl.app.experiments.aggregate import Run

    def run(algo: str, seed: int, returns: list[float], first_learning: int = 2) -> Run:
        zeros = np.zeros(len(returns))
        return Run(
            algo,
            seed,
            np.array(returns, dtype=float),
            first_learning,
            zeros,
            zeros,
            zeros,
            {"return_mean": returns[-1], "violation_rate": 0.0, "collisions": 0.0, "off_road": 0.0},
            1.0,
        )

    # the two warm-up episodes score high at random: they must not count as reaching the threshold
    slow = [10.0, 10.0] + [0.0] * 8 + [10.0] * 10
    fast = [10.0, 10.0] + [0.0] * 1 + [10.0] * 17
    dips = [10.0, 10.0] + [10.0] * 3 + [0.0] * 2 + [10.0] * 13  # reaches early, stable only after the dip
    summary = summarise(
        {
            "ddpg": [run("ddpg", 0, slow), run("ddpg", 1, slow)],
            "pom-sddpg": [run("pom-sddpg", 0, fast), run("pom-sddpg", 1, dips)],
        }
    )
    assert summary["window"] == 1 and summary["first_learning_episode"] == 3
    assert summary["threshold"] == pytest.approx(9.0)
    rows = {row["algo"]: row for row in summary["rows"]}
    assert rows["ddpg"]["episodes_to_threshold"].startswith("11 ")
    assert rows["pom-sddpg"]["episodes_to_threshold"].startswith("6 ")  # episodes 4 and 8
    np.testing.assert_allclose(smooth(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])


def test_results_page_is_assembled_from_the_summaries(comparison, tmp_path: Path) -> None:
    from pomsrl.app.experiments.disturbance import DisturbanceConfig, run_disturbance_study
    from pomsrl.app.experiments.report import write_results

    out, cfg, _ = comparison
    write_report(out, cfg.algos, cfg.seeds)
    study = tmp_path / "disturbance"
    run_disturbance_study(DisturbanceConfig(eps=(0.0, 3.0), seeds=(0,)), study, progress=False)
    page_path, left_out = write_results(study, [out], tmp_path / "docs" / "results.md")
    page = page_path.read_text()
    assert left_out == [] and "Left out" not in page
    assert "pomsrl experiment disturbance --eps 0,3 --seeds 0" in page
    assert "pomsrl experiment compare --algos ddpg,rrs-sddpg --seeds 0,1 --episodes 2" in page
    assert "### Conclusion: car_following, 2 episodes" in page and "RRS-SDDPG becomes stable sooner" in page
    assert "Holm-corrected" in page and "Baseline controllers on the same test episodes:" in page
    assert "| oracle | " in page and "shielded_seeds_without_crash" in page
    assert "| eval_crashes |" in page and "a collision or leaving the road" in page
    assert "- Robustness shrinks as eps grows: **" in page
    assert "4 runs of 2 episodes through the `local` executor" in page and "CPU-hours" in page
    assert "--executor ray --address HEAD:6379" in page
    # the page's commands carry what tests/test_docs.py needs to run them on a small budget
    shell = [block for block in blocks(page_path) if block.language == "sh"]
    assert [bool(block.marker("skip")) for block in shell] == [False, False, False, True]
    assert "--eps 0,5 --seeds 1 " in shell[1].runnable_text(tmp_path)
    assert "--algos ddpg,pom-sddpg --seeds 1 --episodes 2 --baselines idm " in shell[2].runnable_text(tmp_path)
    for figure in ("disturbance/fig7_monitoring.png", "compare_car_following_2/fig8_returns.png"):
        assert f"(results/data/{figure})" in page and (tmp_path / "docs" / "results" / "data" / figure).exists()


def test_results_page_regenerates_from_its_records_alone(comparison, tmp_path: Path) -> None:
    """The records beside the page are all it needs: with the experiment folders gone, the command
    at its top writes the same page again (and into another folder, the same but for its paths)."""
    import shutil

    from pomsrl.app.cli import main
    from pomsrl.app.experiments.disturbance import DisturbanceConfig, run_disturbance_study
    from pomsrl.app.experiments.report import write_results

    out, cfg, _ = comparison
    write_report(out, cfg.algos, cfg.seeds)
    folder = shutil.copytree(out, tmp_path / "compare")
    study = tmp_path / "disturbance"
    run_disturbance_study(DisturbanceConfig(eps=(0.0, 3.0), seeds=(0,)), study, progress=False)
    page_path, _ = write_results(study, [folder], tmp_path / "docs" / "results.md")
    page = page_path.read_text()
    shutil.rmtree(folder)
    shutil.rmtree(study)
    command = blocks(page_path)[0].text.strip()  # the first block of the page
    assert command.startswith("pomsrl experiment report --disturbance ")
    assert main(command.split()[1:]) == 0
    assert page_path.read_text() == page
    assert "4 runs of 2 episodes through the `local` executor" in page  # the runs' walls are recorded
    elsewhere = tmp_path / "elsewhere" / "results.md"
    assert main([*command.split()[1:-2], "--out", str(elsewhere)]) == 0
    moved = elsewhere.read_text().replace(str(elsewhere.parent), str(page_path.parent))
    assert moved.replace(str(elsewhere), str(page_path)) == page


def test_two_comparisons_of_one_scenario_and_budget_are_refused(comparison, tmp_path: Path) -> None:
    import shutil

    from pomsrl.app.experiments.report import write_results

    out, cfg, _ = comparison
    write_report(out, cfg.algos, cfg.seeds)
    again = shutil.copytree(out, tmp_path / "again", ignore=shutil.ignore_patterns("*.pt"))
    with pytest.raises(ExperimentError, match=r"are both car_following_2 .*give one of them"):
        write_results(None, [out, again], tmp_path / "results.md")
    assert not (tmp_path / "results").exists()  # refused before any record is written


def test_results_page_needs_the_experiments(tmp_path: Path) -> None:
    from pomsrl.app.experiments.report import write_results

    with pytest.raises(ExperimentError, match=r"has no summary.json; run the experiment first"):
        write_results(tmp_path / "none", [tmp_path / "none"], tmp_path / "results.md")


def test_returns_figure_has_one_panel_per_algorithm(comparison) -> None:
    from pomsrl.app.experiments.aggregate import load_runs, returns_figure

    out, cfg, _ = comparison
    runs = load_runs(out, cfg.algos, cfg.seeds)
    figure = returns_figure(runs, summarise(runs))
    assert [axis.get_title() for axis in figure.axes] == ["(a) ddpg", "(b) rrs-sddpg"]
    assert all(axis.get_xlabel() == "episode" for axis in figure.axes)


@pytest.mark.parametrize(
    ("seeds", "reason"),
    [("0", "at least 1 seed"), ("-2", "at least 1 seed"), (",", "at least 1 seed"), ("3,-1", "seeds are >= 0")],
)
def test_no_seeds_or_negative_seeds_are_refused_in_one_line(
    seeds: str, reason: str, capsys: pytest.CaptureFixture
) -> None:
    from pomsrl.app.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["experiment", "compare", f"--seeds={seeds}", "--aggregate-only"])
    assert exit_info.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error.startswith("pomsrl experiment compare: error: argument --seeds:") and reason in error


def test_a_budget_of_fewer_episodes_than_environments_still_compares(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """The shipped config steps 4 environments: 2 episodes of steps must still end whole episodes."""
    from pomsrl.app.cli import main

    out = tmp_path / "compare"
    command = ["experiment", "compare", "--algos", "ddpg", "--seeds", "1", "--episodes", "2", "--baselines", "idm"]
    assert main([*command, "--out", str(out)]) == 0
    assert "ddpg: episodes to threshold" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["budget_episodes"] >= 2 and [row["algo"] for row in summary["rows"]] == ["ddpg"]
    run = out / "ddpg" / "seed-0"
    kinds = [json.loads(line)["kind"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert kinds.count("train") >= 2 and "eval" in kinds and "test" in kinds and (run / "best.pt").is_file()


def test_results_page_of_one_experiment_says_which_was_left_out(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    from pomsrl.app.cli import main
    from pomsrl.app.experiments.disturbance import DisturbanceConfig, run_disturbance_study

    study = tmp_path / "study"
    run_disturbance_study(DisturbanceConfig(eps=(0.0,), seeds=(0,)), study, progress=False)
    monkeypatch.chdir(tmp_path)  # no runs/compare here
    page_path = tmp_path / "results.md"
    assert main(["experiment", "report", "--disturbance", str(study), "--out", str(page_path)]) == 0
    out = capsys.readouterr().out
    assert "left out the algorithm comparison: runs/compare has no summary.json" in out
    page = page_path.read_text()
    assert "## Disturbance study (Figs. 6 and 7)" in page and "## Algorithm comparison" not in page
    assert "CPU-hours" not in page and "Left out the algorithm comparison: runs/compare has no summary.json" in page


def test_a_given_experiment_folder_without_results_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from pomsrl.app.cli import main

    missing = tmp_path / "nothing"
    assert main(["experiment", "report", "--compare", str(missing), "--out", str(tmp_path / "results.md")]) == 1
    error = capsys.readouterr().err.strip()
    assert error == (
        f"pomsrl experiment: error: {missing} has no summary.json; run the experiment first (see docs/results.md)"
    )


def test_a_crash_is_every_termination_in_new_summaries_and_old_ones_alike() -> None:
    from pomsrl.agents.episode import OUTCOMES, outcome_group
    from pomsrl.agents.evaluation import summarise as summarise_episodes
    from pomsrl.app.experiments.aggregate import _crashes

    def row(ended_by: str) -> dict:
        return {
            "return": 1.0, "length": 10, "rho_mean": 0.1, "violation_rate": 0.0, "ended_by": ended_by,
            "shield_interventions": 0, **{name: int(outcome_group(ended_by) == name) for name in OUTCOMES},
        }  # fmt: skip

    ends = ["pole_fell", "collision_rear", "off_road", "time_limit", "fmu_error", "cart_out"]
    summary = summarise_episodes([row(ended_by) for ended_by in ends])
    assert (summary["terminations"], summary["failures"], summary["collisions"]) == (4, 1, 1)
    assert _crashes(summary) == 4  # the task's two ends, the collision and the off-road; not the FMU's error
    old = {key: value for key, value in summary.items() if key != "terminations"}
    old["failures"] = 3.0  # before: every end outside the counted groups, task ends and FMU errors alike
    assert _crashes(old) == 5


def test_the_side_by_side_table_sets_each_comparison_in_its_column() -> None:
    from pomsrl.app.experiments.report import side_by_side

    def tests(pom_collisions_diff: float, p: float) -> list[dict]:
        return [
            {
                "algo": "pom-sddpg",
                "episodes_to_threshold_diff": 5.0,
                "episodes_p": 0.9,
                "train_collisions_diff": pom_collisions_diff,
                "collisions_p": p,
                "final_return_diff": 1.0,
                "final_return_p": 0.5,
            }
        ]

    car = (
        {"algos": ["ddpg", "pom-sddpg"], "episodes": 1000, "scenario": "cut_in"},
        {
            "rows": [
                {"algo": "ddpg", "seeds_without_eval_crash": "7/10", "eval_return_pct_oracle": "90.5 [88, 93]"},
                {"algo": "pom-sddpg", "seeds_without_eval_crash": "10/10", "eval_return_pct_oracle": "99 [98, 100]"},
            ],
            "baselines": [
                {"controller": "idm", "eval_crashes": 6, "eval_collisions": 6, "eval_off_road": 0, "episodes": 20}
            ],
            "tests": tests(-200.0, 0.0003),
        },
    )
    task = (
        {"algos": ["ddpg"], "episodes": 120, "task": "cartpole"},
        {"rows": [{"algo": "ddpg", "seeds_without_eval_crash": "1/5"}], "baselines": [], "tests": []},
    )
    lines = side_by_side([car, task])
    assert "| | cut_in, 1000 episodes | task cartpole, 120 episodes |" in lines
    assert "| idm: test episodes with a crash | 6/20 | n/a |" in lines
    assert "| ddpg: seeds without a test crash | 7/10 (90.5 % of the oracle) | 1/5 |" in lines
    assert "| pom-sddpg: seeds without a test crash | 10/10 (99 % of the oracle) | n/a |" in lines
    collisions = next(line for line in lines if line.startswith("| pom-sddpg collides less than DDPG"))
    assert (
        collisions == "| pom-sddpg collides less than DDPG during training | **confirmed** (p 0.0009) | not tested |"
    )  # Holm: 3 claims tested
    stable = next(line for line in lines if line.startswith("| POM-SDDPG learns in a shorter time"))
    assert "no difference (p 1)" in stable  # 5 more episodes to the threshold: the claimed sign is negative


def test_the_full_scale_is_estimated_from_the_least_disturbed_car_comparison() -> None:
    """Other work on the machine only adds to a run's time: the cost per episode comes from the
    car comparison that measured the least, never from a task (whose episodes differ)."""
    from pomsrl.app.experiments.record import Record
    from pomsrl.app.experiments.report import _cost_record

    def record(walls: list[float], episodes: int, **config: str) -> Record:
        return Record(Path("r"), Path("f"), walls, {}, {"episodes": episodes, **config})

    crowded, quiet, task = record([1000.0, 1200.0], 1000), record([500.0, 480.0], 1000), record([10.0], 1000, task="x")
    assert _cost_record([crowded, quiet, task]) == 1
    assert _cost_record([quiet, crowded]) == 0
    assert _cost_record([record([300.0], 100), quiet]) == 1  # per episode: 3 s against 0.49 s
    assert _cost_record([record([], 1000), task]) == 1  # no car comparison with walls: the last one
