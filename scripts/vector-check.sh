#!/usr/bin/env bash
# Which hot loops did the compiler vectorise? Counts the scalar (vsqrtsd, vdivsd) and packed
# (vsqrtpd, vdivpd) square roots and divisions in every function of a binary whose name matches
# a pattern: a loop written in `crate::lanes` form that shows only scalar ones did not vectorise.
# Usage: scripts/vector-check.sh [BINARY] [PATTERN]
#   scripts/vector-check.sh target/release/dustysph 'DirectSources|density_sums|PairTerms|PairLanes'
set -euo pipefail
bin=${1:-target/release/dustysph}
pattern=${2:-'gravity_on_groups|density_sums|PairTerms|PairLanes|drag_chunk|gas_density_at'}
printf "%7s %7s  %s\n" scalar packed "function (its sqrt and div instructions, all copies)"
objdump -d --no-show-raw-insn -C "$bin" | awk -v re="$pattern" '
/^[0-9a-f]+ <.*>:$/ { name = $0; sub(/^[0-9a-f]+ </, "", name); sub(/>:$/, "", name); on = (name ~ re) }
on && /vsqrtsd|vdivsd/ { scalar[name]++ }
on && /vsqrtpd|vdivpd/ { packed[name]++ }
END {
    for (k in scalar) printf "%7d %7d  %s\n", scalar[k], packed[k] + 0, k
    for (k in packed) if (!(k in scalar)) printf "%7d %7d  %s\n", 0, packed[k], k
}' | sort -k3
