#!/usr/bin/env bash
# Mutation testing of gazelink's pure core, module by module, each against its own unit tests
# only (not in CI: a module takes minutes).
#
#   bench/mutation.sh [--label before|after] [module ...]     (default: every module below, label "after")
#
# MUTATION_RESUME=1 keeps each module's mutmut cache (.mutation-cache/, not in git) and starts from
# it: mutmut then re-tests only the mutants not killed yet (a killed mutant stays killed when tests
# are added), so a run after new tests costs the survivors, not the whole module; a module's first
# after run starts from its before run's cache.
# MUTATION_MAX_SECONDS=S stops a module's run after S seconds and records the mutants it tested
# (partial); with MUTATION_RESUME a later run goes on from there.
#
# --label before runs each module against its original test file only (the last one listed: the
# edge tests that kill its mutants are files of their own), which is how it stood before them.
#
# mutmut (2.x) writes each mutant into the source file, so it runs in a scratch copy of the
# working tree, never in the tree itself: an interrupted run cannot leave a bug behind. The copy
# gets its own `gazelink` namespace (symlinks, the same mapping as pyproject's package-dir) on
# PYTHONPATH, ahead of the editable install. Scores go to bench/results/mutation.json (one entry
# per module and label, survivors with their diffs); bench/mutation_report.py prints the table.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
py="$root/.venv/bin/python"
mutmut="$root/.venv/bin/mutmut"
[ -x "$mutmut" ] || { echo "mutation.sh: mutmut is missing: .venv/bin/python -m pip install -e '.[mutation]'" >&2; exit 2; }

# module name -> "source file|its unit tests" (space-separated; the fast edge tests first, so
# with -x most mutants die in a second)
declare -A MODULES=(
  [codec]="protocol/codec.py|tests/protocol/test_codec_edges.py tests/protocol/test_codec.py"
  [messages]="protocol/messages.py|tests/protocol/test_messages_edges.py tests/protocol/test_codec.py"
  [clock]="protocol/clock.py|tests/protocol/test_clock_edges.py tests/protocol/test_clock.py"
  [recording]="protocol/recording.py|tests/protocol/test_recording_edges.py tests/protocol/test_recording.py"
  [animation]="receiver/animation.py|tests/receiver/test_animation_edges.py tests/receiver/test_animation.py"
  [scene]="receiver/scene.py|tests/receiver/test_scene_edges.py tests/receiver/test_geometry.py"
  [viewpoint]="receiver/viewpoint.py|tests/receiver/test_viewpoint_edges.py tests/receiver/test_viewpoint.py"
  [stereo]="receiver/stereo.py|tests/receiver/test_stereo_edges.py tests/receiver/test_viewpoint.py"
  [blinks]="sender/blinks.py|tests/sender/test_blinks_edges.py tests/sender/test_blinks.py"
  [lids]="sender/lids.py|tests/sender/test_lids_edges.py tests/sender/test_lids.py"
  [fixation]="sender/fixation.py|tests/sender/test_fixation_edges.py tests/sender/test_fixation.py"
  [snapping]="sender/snapping.py|tests/sender/test_snapping_edges.py tests/sender/test_snapping.py"
  [gaze]="sender/gaze.py|tests/sender/test_gaze_edges.py tests/sender/test_gaze.py"
  [calibration]="sender/calibration/fit.py|tests/sender/test_calibration_edges.py tests/sender/test_calibration.py"
  [profile]="sender/calibration/profile.py|tests/sender/test_profile_edges.py tests/sender/test_calibration.py"
  [targets]="sender/calibration/targets.py|tests/sender/test_targets_edges.py tests/sender/test_calibration.py"
)
ORDER=(codec clock animation fixation blinks messages recording scene viewpoint stereo lids snapping gaze calibration profile targets)

label=after
if [ "${1:-}" = "--label" ]; then label=$2; shift 2; fi
wanted=("$@")
[ ${#wanted[@]} -gt 0 ] || wanted=("${ORDER[@]}")
for m in "${wanted[@]}"; do
  [ -n "${MODULES[$m]:-}" ] || { echo "mutation.sh: unknown module '$m' (known: ${ORDER[*]})" >&2; exit 2; }
done

scratch=$(mktemp -d /tmp/gazelink-mutation.XXXXXX)
trap 'rm -rf "$scratch"' EXIT
mkdir -p "$scratch/tree"
git ls-files -co --exclude-standard -z | tar --null --ignore-failed-read -T - -cf - | tar -xf - -C "$scratch/tree"
for pkg in protocol sender receiver models; do ln -s "../$pkg" "$scratch/tree/gazelink/$pkg"; done

cd "$scratch/tree"
export PYTHONPATH="$scratch/tree"
# the copy, not the working tree, is what the tests import
"$py" -c 'import gazelink.protocol.codec as c, sys; sys.exit(0 if c.__file__.startswith(sys.argv[1]) else 1)' "$scratch" ||
  { echo "mutation.sh: the scratch copy's gazelink is not the one imported" >&2; exit 1; }

for m in "${wanted[@]}"; do
  src=${MODULES[$m]%%|*}
  tests=${MODULES[$m]#*|}
  [ "$label" = before ] && tests=${tests##* }
  rm -f .mutmut-cache
  kept="$root/.mutation-cache/$m.$label"
  # an after run may start from the before run: its tests are the before tests and more, so what
  # they killed stays killed
  seed=$kept
  [ -f "$seed" ] || [ "$label" != after ] || seed="$root/.mutation-cache/$m.before"
  [ "${MUTATION_RESUME:-}" = 1 ] && [ -f "$seed" ] && cp "$seed" .mutmut-cache
  echo "== $m: $src against $tests"
  start=$(date +%s)
  # SIGINT, not TERM: mutmut's finally puts the unmutated source back
  cap=()
  # (and KILL a minute later: an interrupted mutmut can hang waiting for its worker)
  [ -n "${MUTATION_MAX_SECONDS:-}" ] && cap=(timeout -s INT -k 60 "$MUTATION_MAX_SECONDS")
  # -B: no bytecode of a mutant is cached; -x: the first failing test kills the mutant.
  # mutmut times a run out at 10x its baseline run; the time base only sets "suspicious".
  rc=0
  "${cap[@]}" "$mutmut" run --paths-to-mutate "$src" --tests-dir "$(dirname "${tests%% *}")" \
    --runner "$root/bench/mutation_runner.sh $py -B -m pytest -x -q -p no:cacheprovider -p no:xdist -p no:randomly $tests" \
    --test-time-base 30 --simple-output --no-progress >"$scratch/$m.log" 2>&1 || rc=$?
  # whatever stopped it, the next module must not see a mutant left in the copy
  cp "$root/$src" "$src"
  # A run that timed out (10x the baseline: easy on a loaded machine) is tried once more, after a
  # fresh baseline: only a mutant that hangs its tests again counts as a timeout (mutmut counts
  # those as caught).
  for id in $("$py" -c 'import sqlite3,sys; print(*[r[0] for r in sqlite3.connect(sys.argv[1]).execute(
      "select id from Mutant where status = ?", ("bad_timeout",))])' .mutmut-cache); do
    "$mutmut" run "$id" --paths-to-mutate "$src" --tests-dir "$(dirname "${tests%% *}")" \
      --runner "$root/bench/mutation_runner.sh $py -B -m pytest -x -q -p no:cacheprovider -p no:xdist -p no:randomly $tests" \
      --test-time-base 300 --simple-output --no-progress >>"$scratch/$m.log" 2>&1 || true
  done
  # mutmut 2 looks a mutant's cached result up by its line's text, so a line with the same text as
  # an earlier one (a second `@dataclass(frozen=True)`) takes that line's result and is not run
  # (its own entry stays untested, or keeps an old survivor's status); run by id, a mutant is
  # looked up by its own line number. So a run that went through (not stopped by
  # MUTATION_MAX_SECONDS: timeout's 124, or 137 after the KILL) runs those one by one.
  if [ "$rc" != 124 ] && [ "$rc" != 137 ]; then
    for id in $("$py" -c 'import sqlite3,sys; print(*[r[0] for r in sqlite3.connect(sys.argv[1]).execute(
        "select m.id from Mutant m join Line l on m.line = l.id where m.status = ? or (m.status != ? and"
        " l.line in (select line from Line group by line having count(*) > 1))", ("untested", "ok_killed"))])' \
        .mutmut-cache); do
      "$mutmut" run "$id" --paths-to-mutate "$src" --tests-dir "$(dirname "${tests%% *}")" \
        --runner "$root/bench/mutation_runner.sh $py -B -m pytest -x -q -p no:cacheprovider -p no:xdist -p no:randomly $tests" \
        --test-time-base 300 --simple-output --no-progress >>"$scratch/$m.log" 2>&1 || true
    done
    cp "$root/$src" "$src"
  fi
  tail -n 3 "$scratch/$m.log"
  if [ "${MUTATION_RESUME:-}" = 1 ]; then mkdir -p "$root/.mutation-cache"; cp .mutmut-cache "$kept"; fi
  partial=()
  [ -n "${MUTATION_MAX_SECONDS:-}" ] && partial=(--partial)
  "$py" "$root/bench/mutation_report.py" record "${partial[@]}" --label "$label" --module "$m" --source "$src" --tests "$tests" \
    --seconds $(( $(date +%s) - start )) --cache .mutmut-cache --mutmut "$mutmut" \
    --out "$root/bench/results/mutation.json"
done
"$py" "$root/bench/mutation_report.py" table --out "$root/bench/results/mutation.json"
