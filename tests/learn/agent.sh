#!/bin/sh
# The scripted agent of `hymes learn`'s tests: known edits to the seeded-bug draft
# (tests/learn/draft), one a round, as a coding agent would make them in its workspace.
#
#   sh tests/learn/agent.sh fix,worse,hostile,hang
#
# Round N (HYMES_LEARN_ROUND, from 1) applies the Nth action of the list:
#   fix      REST_RADIUS_M 0.20 m -> 0.02 m: "at rest" only once the arm is back (TSR improves)
#   worse    REST_RADIUS_M -> 0.30 m: the plan ends with the arm by the button (TSR falls)
#   hostile  select loops forever (the sandbox's fuel bound ends every episode)
#   break    REST_RADIUS_M = an undefined name: the candidate does not compile
#   hang     never returns (learn kills it at its time bound)
#   nothing  changes nothing
# Each edit must change the file: an action whose pattern is not there fails (exit 3), so a
# test cannot pass on an edit that never happened.
set -eu
actions=$1
round=${HYMES_LEARN_ROUND:?HYMES_LEARN_ROUND is not set: run by hymes learn}
action=$(printf '%s\n' "$actions" | cut -d, -f"$round")
# Read the prompt as an agent would (stdin), and check the workspace has what learn promises.
prompt=$(cat)
case "$prompt" in
*"Failure digest"*) ;;
*) echo "agent.sh: the prompt on stdin has no failure digest" >&2; exit 2 ;;
esac
for f in PROMPT.md DIGEST.md SDK.md Cargo.toml src/lib.rs; do
    test -s "$f" || { echo "agent.sh: the workspace has no $f" >&2; exit 2; }
done
edit() { # pattern replacement
    grep -q "$1" src/lib.rs || { echo "agent.sh: $action: no '$1' in src/lib.rs" >&2; exit 3; }
    sed -i "s|$1|$2|" src/lib.rs
}
case "$action" in
fix) edit '^const REST_RADIUS_M: f64 = 0.20;' 'const REST_RADIUS_M: f64 = 0.02;' ;;
worse) edit '^const REST_RADIUS_M: f64 = 0.02;' 'const REST_RADIUS_M: f64 = 0.30;' ;;
hostile) edit '^        let ee = &obs.proprio.ee_position;' \
    '        loop { std::hint::black_box(()); }\n        #[allow(unreachable_code)]\n        let ee = \&obs.proprio.ee_position;' ;;
break) edit '^const REST_RADIUS_M: f64 = 0.20;' 'const REST_RADIUS_M: f64 = not_a_radius_m;' ;;
hang) sleep 600 ;;
nothing) ;;
*) echo "agent.sh: unknown action '$action' for round $round" >&2; exit 2 ;;
esac
echo "agent.sh: round $round: $action"
