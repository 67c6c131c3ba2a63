#!/usr/bin/env bash
# The five mutants issue 19 found surviving, each applied to a scratch copy of the tree and run
# against its module's own unit tests (as bench/mutation.sh runs them): each must now be killed.
#   bench/issue_mutants.sh            the tests as they are: every mutant killed, or exit 1
#   bench/issue_mutants.sh --before   the original test files only (the edge tests left out)
set -euo pipefail
before=false
[ "${1:-}" = --before ] && before=true
cd "$(dirname "$0")/.."
root=$(pwd)
py="$root/.venv/bin/python"
scratch=$(mktemp -d /tmp/gazelink-issue-mutants.XXXXXX)
trap 'rm -rf "$scratch"' EXIT
git ls-files -co --exclude-standard -z | tar --null --ignore-failed-read -T - -cf - | tar -xf - -C "$scratch"
for pkg in protocol sender receiver models; do ln -s "../$pkg" "$scratch/gazelink/$pkg"; done
cd "$scratch"
export PYTHONPATH="$scratch"

# file|python replacement (old -> new, exactly once)|tests
MUTANTS=(
  "protocol/codec.py|    if capture_ns < 0:|    if capture_ns <= 0:|tests/protocol/test_codec_edges.py tests/protocol/test_codec.py"
  "protocol/clock.py|        return statistics.median(s.offset_ns for s in best)|        return statistics.mean(s.offset_ns for s in best)|tests/protocol/test_clock_edges.py tests/protocol/test_clock.py"
  "receiver/animation.py|(blink.blink_count - count - 1 if count|(blink.blink_count - count if count|tests/receiver/test_animation_edges.py tests/receiver/test_animation.py"
  "sender/fixation.py|    velocity_window_ns: int = 30_000_000|    velocity_window_ns: int = 0|tests/sender/test_fixation_edges.py tests/sender/test_fixation.py"
  "sender/fixation.py|    saccade_deg_s: float = 60.0|    saccade_deg_s: float = 120.0|tests/sender/test_fixation_edges.py tests/sender/test_fixation.py"
)
status=0
for m in "${MUTANTS[@]}"; do
  IFS='|' read -r file old new tests <<<"$m"
  $before && tests=${tests##* }
  cp "$file" "$file.orig"
  "$py" - "$file" "$old" "$new" <<'PY'
import sys
path, old, new = sys.argv[1:]
text = open(path).read()
assert text.count(old) == 1, f"{path}: {old!r} found {text.count(old)} times"
open(path, "w").write(text.replace(old, new))
PY
  if "$py" -B -m pytest -x -q -p no:cacheprovider -p no:xdist $tests >/dev/null 2>&1; then
    echo "SURVIVED  $file: $old -> $new"; status=1
  else
    echo "killed    $file: $old -> $new"
  fi
  mv "$file.orig" "$file"
done
exit $status
