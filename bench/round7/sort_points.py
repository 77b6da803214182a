# Rewrites a BAL file with its points sorted by the cameras that see them
# (round 7 of issue 14, BENCHMARKS.md): python3 sort_points.py IN OUT.
import sys
src, dst = sys.argv[1], sys.argv[2]
lines = open(src).read().split('\n')
nc, npnt, nobs = map(int, lines[0].split())
obs = [lines[1+i].split() for i in range(nobs)]
rest = lines[1+nobs:]
vals = ' '.join(rest).split()
cams = vals[:9*nc]; pts = vals[9*nc:9*nc+3*npnt]
by_pt = {}
for o in obs:
    by_pt.setdefault(int(o[1]), []).append(o)
key = lambda p: tuple(sorted(int(o[0]) for o in by_pt[p]))
order = sorted(range(npnt), key=key)
new_index = {p: i for i, p in enumerate(order)}
out = [f"{nc} {npnt} {nobs}"]
newobs = []
for p in order:
    for o in by_pt[p]:
        newobs.append((int(o[0]), new_index[p], o[2], o[3]))
newobs.sort(key=lambda t: (t[0], t[1]))   # BAL convention: sorted by camera? keep by camera then point
for c, p, x, y in newobs:
    out.append(f"{c} {p} {x} {y}")
out += cams
for p in order:
    out += pts[3*p:3*p+3]
open(dst, 'w').write('\n'.join(out) + '\n')
