#!/usr/bin/env bash
# Mutation testing of AFSP's core modules with mutmut (not part of CI: it is slow). See docs/testing.md.
#
#   scripts/mutation.sh                 # every core module, every mutant
#   scripts/mutation.sh grid plan auth  # some modules
#   MUTATION_SAMPLE=3 scripts/mutation.sh mpc   # every 3rd mutant of a module (a deterministic sample)
#   scripts/mutation.sh --list          # the modules and the tests each is run against
#
# Each module is mutated in its own scratch copy of src/ and tests/ (under $MUTATION_WORK), against only the
# tests of its own folder, so that one module's run takes minutes, not hours; the work tree is never modified.
# mutmut then runs, for each mutant, only the selected tests that execute the mutated function.
#
# Environment: PYTHON (an interpreter with afsp's dependencies and mutmut: pip install -e '.[dev,mutation]'),
# MUTATION_JOBS (parallel mutants, default 2), MUTATION_SAMPLE (N: run every N-th mutant, default 1 = all),
# MUTATION_WORK (scratch folder, default ${TMPDIR:-/tmp}/afsp-mutation), MUTATION_KEEP=1 (reuse a module's
# earlier scratch copy and its results instead of starting afresh; mutmut itself resets verdicts when the tests
# change, so after adding tests start afresh), MUTATION_RETEST=1 (after adding tests: a fresh copy with the new
# tests, run only the previous run's survivors and no-tests, and report the previous run with their new verdicts:
# tests were only added, so a mutant killed before stays killed). PYTHON must have afsp installed (pip install -e .) for the tests
# that start the CLI in a subprocess, and not from another checkout than this one.
#
# Output: one line per module — mutants run, killed, survived, without a covering test, timed out, and the score
# killed / (run); the survivors' names go to $MUTATION_WORK/<module>/survivors.txt (`mutmut show NAME` there
# prints the diff of one).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PYTHON=${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3 )}
PYTHON=$(command -v "$PYTHON" || echo "$PYTHON")
case $PYTHON in /*) ;; *) PYTHON=$ROOT/$PYTHON ;; esac
JOBS=${MUTATION_JOBS:-2}
SAMPLE=${MUTATION_SAMPLE:-1}
WORK=${MUTATION_WORK:-${TMPDIR:-/tmp}/afsp-mutation}

# name | file to mutate | tests it is run against | optional mutant-name pattern (a part of the file)
MODULES=(
  "planner|src/afsp/planning/semantic_astar.py|tests/planning/|"
  "grid|src/afsp/planning/grid.py|tests/planning/|"
  "reference|src/afsp/planning/reference.py|tests/planning/|"
  "mpc|src/afsp/control/mpc.py|tests/control/test_mpc.py tests/control/test_mpc_mutants.py tests/control/test_mpc_qp.py tests/control/test_mpc_conditioning.py tests/control/test_osqp_guard.py tests/control/test_passing.py tests/control/test_vehicle.py|"
  "topology|src/afsp/perception/topology.py|tests/perception/test_topology.py tests/perception/test_topology_mutants.py|"
  "plan|src/afsp/decision/plan.py|tests/decision/|"
  "verify|src/afsp/decision/verify.py|tests/decision/|"
  "acceptance|src/afsp/planning/refinement/acceptance.py|tests/refinement/|"
  "refiner|src/afsp/planning/refinement/refiners.py|tests/refinement/test_refine_rules.py tests/refinement/test_refine_rules_mutants.py tests/refinement/test_refine_llm.py|"
  "blend|src/afsp/control/switching.py|tests/control/test_switching.py tests/control/test_switching_mutants.py|"
  "switching|src/afsp/runtime/switching.py|tests/runtime/test_models.py tests/runtime/test_switching_mutants.py|"
  "faults|src/afsp/runtime/faults.py|tests/runtime/test_models.py tests/runtime/test_garbage_never_planned.py tests/runtime/test_faults_mutants.py|"
  "metrics|src/afsp/experiments/metrics.py|tests/runtime/test_metrics_mutants.py tests/runtime/test_closed_loop.py::test_metrics_of_a_hand_made_straight_drive tests/runtime/test_closed_loop.py::test_metrics_of_a_hand_made_weaving_drive tests/runtime/test_closed_loop.py::test_a_slow_step_counts_as_a_missed_deadline tests/runtime/test_closed_loop.py::test_a_failed_run_names_why_it_failed|"
  "auth|src/afsp/service/app.py|tests/service/test_service_security.py|*Gate*_authorise*"
)

if [ "${1:-}" = "--list" ]; then
  for spec in "${MODULES[@]}"; do IFS='|' read -r name file tests pattern <<<"$spec"
    printf '%-11s %s%s  <-  %s\n' "$name" "$file" "${pattern:+ ($pattern)}" "$tests"; done
  exit 0
fi
if ! "$PYTHON" -c "import mutmut, numpy, pytest" 2>/dev/null; then
  echo "error: $PYTHON cannot import mutmut and the test dependencies; install them with: pip install -e '.[dev,mutation]'" >&2
  exit 2
fi

wanted=("$@")
selected=()
for spec in "${MODULES[@]}"; do
  name=${spec%%|*}
  if [ ${#wanted[@]} -eq 0 ] || printf '%s\n' "${wanted[@]}" | grep -qx "$name"; then selected+=("$spec"); fi
done
for w in "${wanted[@]}"; do
  printf '%s\n' "${MODULES[@]}" | cut -d'|' -f1 | grep -qx "$w" || { echo "error: unknown module '$w' (see --list)" >&2; exit 2; }
done

mutmut() { "$PYTHON" -m mutmut "$@"; }
summary=()
for spec in "${selected[@]}"; do
  IFS='|' read -r name file tests pattern <<<"$spec"
  ws=$WORK/$name
  retest=()
  if [ "${MUTATION_RETEST:-0}" = 1 ]; then
    [ -f "$ws/picked.tsv" ] || { echo "error: MUTATION_RETEST: no earlier run of $name in $ws" >&2; exit 2; }
    cp "$ws/picked.tsv" "$WORK/$name.previous.tsv"
    mapfile -t retest < <(awk -F'\t' '$2=="survived" || $2=="no tests" {print $1}' "$WORK/$name.previous.tsv")
    if [ ${#retest[@]} -eq 0 ]; then echo "== $name: no survivors to re-test" >&2; continue; fi
  fi
  if [ "${MUTATION_KEEP:-0}" != 1 ] || [ ! -d "$ws" ] || [ ${#retest[@]} -gt 0 ]; then
    rm -rf "$ws" && mkdir -p "$ws"
    cp -r src tests pyproject.toml "$ws"/
    find "$ws" -name __pycache__ -prune -exec rm -rf {} +
    # The copy's pyproject has no [tool.mutmut], so mutmut reads this setup.cfg.
    {
      echo "[mutmut]"
      echo "source_paths=src/"
      echo "only_mutate=$file"
      printf 'pytest_add_cli_args=\n    -p\n    no:cacheprovider\n    -q\n    -x\n'
      echo "pytest_add_cli_args_test_selection="
      for t in $tests; do echo "    $t"; done
    } >"$ws/setup.cfg"
  fi
  echo "== $name: $file against $tests (sample 1/$SAMPLE, $JOBS jobs)" >&2
  started=$(date +%s)
  (
    cd "$ws"
    # mutmut puts the mutated copy first on the tests' sys.path itself (and drops the copy's unmutated src/); a
    # PYTHONPATH naming the mutated copy confuses that (collection then finds no afsp), so none is passed on.
    # Tests that start `python -m afsp...` in a subprocess get the environment's afsp (unmutated): they cannot
    # kill a mutant, they only need to pass.
    unset PYTHONPATH
    names=()
    if [ ${#retest[@]} -gt 0 ]; then
      names=("${retest[@]}")
    elif [ "$SAMPLE" != 1 ] || [ -n "$pattern" ]; then
      # Generate the mutants (and the per-test coverage) without running any, then pick the sample.
      mutmut run "__afsp_no_such_mutant__" >run.log 2>&1 || true
      mapfile -t names < <(mutmut results --all true 2>/dev/null | sed -n 's/^ *\([^:]*\): .*/\1/p' \
        | "$PYTHON" -c "
import fnmatch, sys
pattern, step = sys.argv[1], int(sys.argv[2])
names = [n.strip() for n in sys.stdin if not pattern or fnmatch.fnmatch(n.strip(), pattern)]
print('\n'.join(names[::step]))" "$pattern" "$SAMPLE")
    fi
    mutmut run --max-children "$JOBS" "${names[@]}" >>run.log 2>&1 || true
    mutmut results --all true 2>/dev/null | sed -n 's/^ *\([^:]*\): \(.*\)$/\1\t\2/p' >statuses.tsv
    if [ ${#retest[@]} -gt 0 ]; then
      # The earlier verdicts, with the re-tested mutants' new ones (a name mutmut no longer has is an error: the
      # source changed since, and the earlier run must be repeated in full).
      awk -F'\t' 'NR==FNR {now[$1]=$2; next}
        { if ($2=="survived" || $2=="no tests") { if (!($1 in now)) { print "missing " $1 >"/dev/stderr"; exit 3 }
                                                 $2=now[$1] } print $1 "\t" $2 }' OFS='\t' \
        statuses.tsv "$WORK/$name.previous.tsv" >picked.tsv
    elif [ ${#names[@]} -gt 0 ]; then
      printf '%s\n' "${names[@]}" | awk -F'\t' 'NR==FNR {keep[$1]=1; next} keep[$1]' - statuses.tsv >picked.tsv
    else
      cp statuses.tsv picked.tsv
    fi
    awk -F'\t' '$2=="survived" || $2=="no tests" {print $1 "\t" $2}' picked.tsv >survivors.txt
  )
  line=$(awk -F'\t' -v name="$name" -v secs=$(( $(date +%s) - started )) '
    { n[$2]++; total++ }
    END {
      killed = n["killed"] + n["timeout"] + n["segfault"] + n["caught by type check"]
      run = total - n["not checked"] - n["skipped"]
      score = run ? 100 * killed / run : 0
      printf "%-11s run %4d  killed %4d  survived %3d  no-tests %3d  timeout %2d  not-run %3d  score %5.1f%%  (%ds)",
             name, run, killed, n["survived"], n["no tests"], n["timeout"], n["not checked"] + n["skipped"], score, secs
    }' "$ws/picked.tsv")
  echo "$line"
  summary+=("$line")
done
if [ ${#summary[@]} -gt 1 ]; then
  echo "== summary (sample 1/$SAMPLE)"
  printf '%s\n' "${summary[@]}"
fi
