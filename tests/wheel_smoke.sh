#!/usr/bin/env bash
# Wheel smoke test (`make wheel-smoke`): the wheel, installed in a fresh venv outside the
# checkout, works on its own.
#
# Builds the wheel into build/dist/, installs it with its dependencies into a temporary venv,
# then, from another temporary working directory and with a fresh per-user cache
# (POMSRL_CACHE, and HOME pointed at a temporary folder so that nothing can fall back to
# ~/.cache/pomsrl), runs `pomsrl fmus build`, `pomsrl simulate`, a tiny `pomsrl train`, and
# checks that only the `pomsrl` import root is installed (`import agents` / `import monitor`
# fail, `import pomsrl.monitor` works and comes from the venv). Every temporary folder is
# removed on exit. One line per step, with its time.
#
# Environment: SMOKE_PYTHON (default: the checkout's .venv/bin/python, which has pip and
# setuptools) builds the wheel and creates the venv; KEEP=1 keeps the temporary folder.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PYTHON="${SMOKE_PYTHON:-$ROOT/.venv/bin/python}"
DIST="$ROOT/build/dist"

WORK="$(mktemp -d -t pomsrl-wheel-smoke.XXXXXX)"
WORK="$(cd "$WORK" && pwd -P)"
cleanup() {
    local status=$?
    if [[ "${KEEP:-0}" == 1 ]]; then
        echo "wheel-smoke: kept $WORK"
    else
        rm -rf "$WORK"
    fi
    exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

case "$WORK/" in
    "$(cd "$ROOT" && pwd -P)"/*)
        echo "wheel-smoke: the temporary folder $WORK lies inside the checkout; set TMPDIR elsewhere" >&2
        exit 1
        ;;
esac

VENV="$WORK/venv"
RUN="$WORK/run"
LOG="$WORK/log"
mkdir -p "$RUN" "$WORK/home" "$WORK/cache"
START=$SECONDS
STEP_START=$SECONDS

fail() {
    echo "wheel-smoke: FAIL $1" >&2
    if [[ -s "$LOG" ]]; then
        echo "---- last output ----" >&2
        tail -n 40 "$LOG" >&2
    fi
    exit 1
}

# A step: `begin`, one or more quiet `step NAME COMMAND...` (output in $LOG, shown if one
# fails), then `done_step NAME SUMMARY` prints its line with the time since `begin`.
begin() {
    STEP_START=$SECONDS
}

step() {
    local name="$1"
    shift
    if ! "$@" >"$LOG" 2>&1; then
        fail "$name: $*"
    fi
}

done_step() {
    printf 'wheel-smoke: %-8s %4ds  %s\n' "$1" $((SECONDS - STEP_START)) "$2"
}

# 1. The wheel. setuptools reuses build/lib and the file list in pomsrl.egg-info/SOURCES.txt
# between builds, so a module deleted from the source, or one of a package missing from
# pyproject.toml, would still be packed: build from neither (both are regenerated).
clean_build() {
    rm -rf "$ROOT/build/lib" "$ROOT"/build/bdist.* "$ROOT/pomsrl.egg-info"
}
clean_build
mkdir -p "$DIST"
rm -f "$DIST"/pomsrl-*.whl
begin
step wheel "$PYTHON" -m pip wheel --quiet --no-deps -w "$DIST" "$ROOT"
WHEELS=("$DIST"/pomsrl-*.whl)
[[ ${#WHEELS[@]} -eq 1 && -f "${WHEELS[0]}" ]] || fail "wheel: expected one pomsrl wheel in $DIST, found ${WHEELS[*]}"
WHEEL="${WHEELS[0]}"
clean_build
# Every module of the mapped folders and every package-data file must be in the wheel
# (setuptools packs only the packages pyproject.toml lists), and nothing but pomsrl at its top.
step wheel "$PYTHON" - "$WHEEL" "$ROOT" <<'PY'
import sys, tomllib, zipfile
from pathlib import Path

wheel, root = sys.argv[1], Path(sys.argv[2])
names = set(zipfile.ZipFile(wheel).namelist())
tool = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
folders = {package: root / folder for package, folder in tool["package-dir"].items()}
expected = set()
for package, folder in folders.items():
    for path in folder.rglob("*.py"):
        if "__pycache__" not in path.parts:
            expected.add(f"{package.replace('.', '/')}/{path.relative_to(folder).as_posix()}")
for package, patterns in tool.get("package-data", {}).items():
    parts = package.split(".")
    base = next(p for p in sorted(folders, key=len, reverse=True) if parts[: len(p.split("."))] == p.split("."))
    folder = folders[base].joinpath(*parts[len(base.split(".")) :])
    for pattern in patterns:
        expected.update(f"{package.replace('.', '/')}/{p.relative_to(folder).as_posix()}" for p in folder.glob(pattern))
missing = sorted(expected - names)
outside = sorted({n.split("/")[0] for n in names} - {"pomsrl"} - {n.split("/")[0] for n in names if ".dist-info/" in n})
if missing or outside:
    sys.exit(
        f"wheel {wheel}: missing {missing} (a package absent from [tool.setuptools] packages?); "
        f"top-level entries besides pomsrl: {outside}"
    )
print(f"{len(names)} files, every module and package-data file")
PY
done_step wheel "$(basename "$WHEEL") ($(cat "$LOG"), $(du -k "$WHEEL" | cut -f1) KiB)"

# 2. A fresh venv outside the checkout, with the wheel and its dependencies.
begin
step install "$PYTHON" -m venv "$VENV"
step install "$VENV/bin/python" -m pip install --quiet --no-compile "$WHEEL"
done_step install "$VENV ($(du -sm "$VENV" | cut -f1) MiB)"

# 3. The commands, from a working directory that is not the checkout, with a fresh cache.
cd "$RUN"
export HOME="$WORK/home" POMSRL_CACHE="$WORK/cache"
unset POMSRL_FMU_DIR PYTHONPATH PYTHONHOME VIRTUAL_ENV
export PATH="$VENV/bin:$PATH" MPLBACKEND=Agg
POMSRL="$VENV/bin/pomsrl"

begin
step fmus "$POMSRL" fmus build
for name in Vehicle FrontDriver RearDriver Sensor fmi3/Vehicle; do
    [[ -f "$POMSRL_CACHE/fmus/$name.fmu" ]] || fail "fmus: $POMSRL_CACHE/fmus/$name.fmu was not built"
done
done_step fmus "$(grep -c ' built ' "$LOG" || true) built into \$POMSRL_CACHE/fmus"

begin
step simulate "$POMSRL" simulate --out "$RUN/simulate"
[[ -s "$RUN/simulate/trajectory.csv" ]] || fail "simulate: no trajectory.csv"
done_step simulate "$(grep -m 1 'steps, t =' "$LOG")"

# A tiny run of the shipped quickstart config: a few hundred steps, small nets, one evaluation.
cat >"$RUN/tiny.toml" <<'EOF'
algo = "pom-sddpg"
seed = 0

[env]
id = "pomsrl.carfollowing:pomsrl/CarFollowing-v0"

[agent]
actor_hidden = [16, 16]
critic_hidden = [16, 16]
batch_size = 32

[replay]
capacity = 10000

[train]
total_steps = 400
learning_starts = 100
checkpoint_every = 5
eval_episodes = 1
EOF
begin
step train "$POMSRL" train --config "$RUN/tiny.toml" --out "$RUN/train" --no-progress
for name in config.toml checkpoint.pt metrics.jsonl; do
    [[ -s "$RUN/train/$name" ]] || fail "train: no $name in the run folder"
done
done_step train "$(grep -m 1 ' episodes, ' "$LOG" | sed "s|$RUN/||")"

begin
step task "$VENV/bin/python" -c '
import gymnasium, numpy as np
import pomsrl.tasks
task = pomsrl.tasks.load_task("cartpole")
assert task.training_config is not None and task.training_config.is_file(), task.training_config
env = gymnasium.make("pomsrl/Task-v0", task="cartpole")
env.reset(seed=0)
_, reward, *_, info = env.step(np.zeros(1, dtype=np.float32))
rho = info.get("rho")
cars = gymnasium.make("pomsrl/Task-v0", task="car_following")  # its scenario and config lie in pomsrl.carfollowing
cars.reset(seed=0)
_, car_reward, *_, car_info = cars.step(np.zeros(2, dtype=np.float32))
car_rho = car_info.get("rho")
print(f"cartpole: reward {reward}, rho {rho:.3f}, training config {task.training_config.name}; "
      f"car_following: reward {car_reward:.3f}, rho {car_rho:.3f}")
'
done_step task "$(tail -n 1 "$LOG")"

begin
for name in agents monitor cosim fmus tasks integrations carfollowing; do
    if "$VENV/bin/python" -c "import $name" >"$LOG" 2>&1; then
        fail "imports: 'import $name' works in the wheel's venv; only the pomsrl import root may be installed"
    fi
    grep -q "ModuleNotFoundError: No module named '$name'" "$LOG" || fail "imports: 'import $name' failed otherwise"
done
step imports "$VENV/bin/python" -c '
import sys
import pomsrl.agents, pomsrl.carfollowing, pomsrl.cosim, pomsrl.fmus, pomsrl.integrations, pomsrl.monitor, pomsrl.tasks
here = pomsrl.monitor.__file__
if not here.startswith(sys.prefix):
    sys.exit(f"pomsrl.monitor comes from {here}, not from the venv {sys.prefix}")
'
[[ ! -e "$HOME/.cache/pomsrl" ]] || fail "cache: something was written to ~/.cache/pomsrl despite POMSRL_CACHE"
ls "$POMSRL_CACHE"/_pstl_kernel_*.so >/dev/null 2>&1 || fail "cache: the monitor kernel was not compiled into \$POMSRL_CACHE"
done_step imports "agents, monitor, cosim, fmus, tasks, integrations, carfollowing: ModuleNotFoundError; pomsrl.* from the venv"

echo "wheel-smoke: passed in $((SECONDS - START)) s"
