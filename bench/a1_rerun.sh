#!/usr/bin/env bash
# Usage: bench/a1_rerun.sh (after bench/peer_pairs.py has filled its caches and CSVs under /tmp).
# Reruns only Algorithm 1 (new default) on the peer benchmark's pairs, from the same cached SHOT maps.
set -euo pipefail
C=/work/main/target/release/cycomatch
for ds in faust_r tosca_r; do
  D=/work/shared/data/${ds^^}; D=${D/FAUST_R/FAUST_r}; D=${D/TOSCA_R/TOSCA_r}
  out=/tmp/a1_$ds.csv; echo "source,target,err_diam,err_sqrt,flip,seconds" > $out
  python3 -c "
import csv
seen=[]
for r in csv.DictReader(open('/tmp/peer/run/$ds.csv')):
    if (r['source'],r['target']) not in seen: seen.append((r['source'],r['target']))
for s,t in seen: print(s,t)
" | while read s t; do
    $C match $D/off/$s.off $D/off/$t.off --gt-vts $D/corres/$s.vts $D/corres/$t.vts --gt-sym-vts $D/corres/$t.sym.vts --cache /tmp/cycomatch-peer-cache-$ds --json \
      | python3 -c "import json,sys; d=json.load(sys.stdin); print(f\"$s,$t,{d['mean_error_diameter']},{d['mean_error_sqrt_area']},{d['flip_rate']},{d['stages']['algorithm1']['compute_seconds']}\")" >> $out
  done
  python3 -c "
import csv
rows=list(csv.DictReader(open('$out')))
m=lambda k: sum(float(r[k]) for r in rows)/len(rows)
print('$ds', len(rows), 'pairs: err/diam %.4f err/sqrtA %.4f flip %.3f s/pair %.2f' % (m('err_diam'), m('err_sqrt'), m('flip'), m('seconds')))
"
done
