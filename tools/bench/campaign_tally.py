"""Tallies campaign-seeds.sh: per seed, the null dimensions where no difference was found
(p > 0.05) and the given differences' p and largest-over-smallest ratio; then the totals."""
import json
import sys

GIVEN = {("height_m", "z"): 1.5, ("yaw_deg", "yaw"): 2.0}
quiet = nulls = found = given = covered = 0
for path in sys.argv[1:]:
    report = json.load(open(path))
    q = n = 0
    alarms, rows = [], []
    for c in report["conditions"]:
        for d in c["dimensions"]:
            key = (c["condition"], d["dimension"])
            if key in GIVEN:
                lo, hi = d["largest_over_smallest_ci95"]
                given += 1
                found += d["p"] < 0.01
                covered += lo < GIVEN[key] < hi
                rows.append(f"{key[1]} p {d['p']:.1e} ×{d['largest_over_smallest']:.2f} [{lo:.2f}, {hi:.2f}]")
            else:
                n += 1
                q += d["p"] > 0.05
                if d["p"] <= 0.05:
                    alarms.append(f"{key[0]}/{key[1]} p {d['p']:.3f}")
    quiet += q
    nulls += n
    print(f"{path}: {q}/{n} null quiet; {'; '.join(rows)}; alarms: {', '.join(alarms) or 'none'}")
print(f"given found at p < 0.01: {found}/{given}; given ratio inside its interval: {covered}/{given}")
print(f"null dimensions with p > 0.05: {quiet}/{nulls} ({100 * quiet / max(nulls, 1):.0f} %)")
