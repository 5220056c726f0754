"""Tabulate variants.py runs: python tally.py [name=file1,file2 ...] (beside runs_qucb.txt and runs_greedy_ucb.txt)."""
import ast, sys, numpy as np, glob
def rows(files):
    out = {}
    for f in files:
        for line in open(f):
            if line.split(" ",1)[0] and "{'scene'" in line:
                d = ast.literal_eval(line[line.index("{"):])
                out[(d["scene"], d["seed"])] = d
    return out
sets = {"qucb": ["runs_qucb.txt"], "greedy_ucb": ["runs_greedy_ucb.txt"]}
extra = sys.argv[1:]
for e in extra:
    name, files = e.split("=")
    sets[name] = files.split(",")
R = {k: rows(v) for k, v in sets.items()}
keys = sorted(set.intersection(*[set(r) for r in R.values()]))
print(len(keys), "searches")
for k, r in R.items():
    v = [r[x] for x in keys]
    print(f"{k}: reaches {sum(d['reaches'] for d in v)}/{len(v)}, median {np.median([d['cm'] for d in v]):.1f} cm / {np.median([d['deg'] for d in v]):.1f} deg, median BO-phase best {np.median([d['bo_best'] for d in v]):.3f}")
print("| scene | seed | K(training pose) | " + " | ".join(f"{k}: best K, cm / deg" for k in R) + " |")
print("|---|---|---|" + "---|" * len(R))
for x in keys:
    print(f"| {x[0]} | {x[1]} | {R['qucb'][x]['ktrain']:.3f} | " + " | ".join(f"{R[k][x]['best']:.3f}{'' if R[k][x]['reaches'] else ' (miss)'}, {R[k][x]['cm']} / {R[k][x]['deg']}" for k in R) + " |")
