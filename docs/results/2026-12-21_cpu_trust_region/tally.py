import ast, sys, glob, numpy as np
for name in sys.argv[1:]:
    rows = []
    for f in sorted(glob.glob(f"runs_{name}.txt")):
        for line in open(f):
            if line.startswith(name + " {"):
                rows.append(ast.literal_eval(line[len(name) + 1:]))
    rows.sort(key=lambda r: (r["scene"], r["seed"]))
    print(f"{name}: {sum(r['reaches'] for r in rows)}/{len(rows)} median cm {np.median([r['cm'] for r in rows]):.1f} "
          f"deg {np.median([r['deg'] for r in rows]):.1f}  misses " +
          " ".join(f"{r['scene'][-1]}/{r['seed']}:{r['best']-r['ktrain']:+.3f}@{r['cm']}" for r in rows if not r['reaches'])
          + f"  s {np.median([r['s'] for r in rows])}")
