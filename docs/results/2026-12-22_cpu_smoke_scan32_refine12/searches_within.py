"""Smoke's Mobi-pi searches in a lake: per search the chosen pose's distance from the training-relative pose,
its best K against K at that pose, and how many chose within 3 cm / 3 deg (issue 50's bar: 6 of 8).

    python searches_within.py LAKE/smoke
"""
import json, sys, glob
n = w = 0
for f in sorted(glob.glob(sys.argv[1] + "/pose_optimisation_runs/test-*/*/searches.json")):
    for s in json.load(open(f)):
        if s["method"] != "mobipi":
            continue
        n += 1; ok = s["distance_cm"] <= 3 and s["yaw_error_deg"] <= 3; w += ok
        print(s["scene"], s["eval_seed"], s["eval_episode"], "%.1f cm %.1f deg" % (s["distance_cm"], s["yaw_error_deg"]),
              "best %.3f  K(train) %.3f" % (s["best_score"], s["training_pose_score"]), "evals", s["evaluations"], "OK" if ok else "")
print(f"{w} of {n} within 3 cm / 3 deg")
