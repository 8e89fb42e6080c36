"""The learning-curve table of docs/grasp.md §15.1, and its determinism checks.

    python benchmarks/grasp_curve_summary.py CURVE.json OLD.json [CURVE.json OLD.json ...]
    python benchmarks/grasp_curve_summary.py --markdown CURVE.json [CURVE.json ...]

``--markdown``: the rows of §15.1's table (learner × rule × learning trials) and the per-seed
paired intervals, from the curve runs alone.

    python benchmarks/grasp_curve_summary.py --paired CURVE.json [CURVE.json ...]

``--paired`` (docs/grasp.md §16): from the per-evaluation-trial values the runs keep
(``composite_by_learning[n]["per_trial"]``), per learner, scale and seed, the paired 95 % interval
of ``context − reset-15nn`` and ``context − termination`` (same learner, same 300 shared evaluation
trials; the two rules may come from different runs, whose controllers' per-trial values are checked
to be identical), and how many seeds have it above 0, containing 0 and below 0.

Each CURVE.json is a run of ``benchmarks/grasp_learning_curve.py`` (one learner); OLD.json the
earlier run of the same learner at 1,500 / 6,000 learning trials (§7.4 for Q-learning, §14.1 for
Sarsa(λ)).  Checks, per seed: every controller's and reference's performance equals the old run's,
and each rule's composite at the scales both runs have is bit for bit the old one (every key the old
run wrote).  Then, per rule and scale: per-seed gains and paired 95 % intervals against the best
controller, mean ± sd, seeds above 0, states met while learning, rare-state share (evaluation
decisions in states with fewer than 10 learning decisions), median learning visits, decisions and
switches per evaluation trial; and the references.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def _runs(path):
    with open(path, encoding="utf-8") as fh:
        data = json.load(fh)
    return {r["seed"]: r for r in data["runs"]}


def _check(new, old):
    ok_pol, ok_comp, n_cmp = True, True, 0
    for s in sorted(set(new) & set(old)):
        for n, a in new[s]["composite_by_learning"].items():
            b = old[s]["composite_by_learning"].get(n)
            if b is None:
                continue
            for k in b["policies"]:
                if a["policies"][k] != b["policies"][k]:
                    ok_pol = False
                    print(f"  DIFFERENT policy: seed {s}, {n}, {k}: {a['policies'][k]['mean']} vs "
                          f"{b['policies'][k]['mean']}")
            ok_pol &= a["references"] == b["references"] and a["best_controller"] == b["best_controller"]
            for rule, v in a["by_choice"].items():
                w = b["by_choice"].get(rule)
                if w is None:
                    continue
                n_cmp += 1
                same = all(v[k] == w[k] for k in w)
                ok_comp &= same
                if not same:
                    print(f"  DIFFERENT composite: seed {s}, {n}, {rule}: gain {v['gain']} vs {w['gain']}")
    return ok_pol, ok_comp, n_cmp


def _ci(v):
    d = v["paired_difference"]
    return f"{d['mean']:+.3f} [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]"


def main(args):
    for new_path, old_path in zip(args[::2], args[1::2]):
        new, old = _runs(new_path), _runs(old_path)
        seeds = sorted(new)
        learner = new[seeds[0]]["composite"]["settings"]["learner"]
        print(f"== {new_path} (learner {learner}; seeds {seeds}) against {old_path}")
        ok_pol, ok_comp, n_cmp = _check(new, old)
        print(f"  determinism: controllers and references identical on every seed and scale: {ok_pol}; "
              f"composite rows at the shared scales identical ({n_cmp} seed-rule-scale rows): {ok_comp}")
        scales = list(new[seeds[0]]["composite_by_learning"])
        c0 = new[seeds[0]]["composite_by_learning"][scales[0]]
        print(f"  best controller per seed {[new[s]['composite_by_learning'][scales[0]]['best_controller'] for s in seeds]}"
              "; " + "; ".join(f"{k} " + ", ".join(f"{new[s]['composite_by_learning'][scales[0]]['policies'][k]['mean']:.3f}"
                                                  for s in seeds) for k in c0["policies"]))
        for ref in c0["references"]:
            vs = [new[s]["composite_by_learning"][scales[0]]["references"][ref] for s in seeds]
            g = [100 * v["gain"] for v in vs]
            print(f"  reference {ref}: {np.mean(g):+.1f} ± {np.std(g, ddof=1):.1f} % {[round(x, 1) for x in g]}; "
                  f"above 0 on {sum(v['gain_ci_above'] for v in vs)}/{len(vs)}")
        for rule in c0["by_choice"]:
            for n in scales:
                vs = [new[s]["composite_by_learning"][n]["by_choice"].get(rule) for s in seeds]
                if any(v is None for v in vs):
                    continue
                g = [100 * v["gain"] for v in vs]
                print(f"  {rule:<11} {n:>6}: gain {np.mean(g):+.1f} ± {np.std(g, ddof=1):.1f} % "
                      f"{[round(x, 1) for x in g]}; above 0 on {sum(v['gain_ci_above'] for v in vs)}/{len(vs)}")
                print(f"      paired per seed: {'; '.join(_ci(v) for v in vs)}")
                print(f"      states met {[v['contexts_seen_while_learning'] for v in vs]}; decision states "
                      f"{[v.get('decision_states_while_learning') for v in vs]}; rare-state share "
                      f"{[round(v['rare_state_decisions'], 3) if 'rare_state_decisions' in v else None for v in vs]}; "
                      f"median visits {[v.get('median_learning_visits') for v in vs]}; unseen "
                      f"{[round(v['unseen_state_decisions'], 4) for v in vs]}; decisions/trial "
                      f"{[round(v['decisions_per_trial'], 2) for v in vs]}; switches/trial "
                      f"{[round(v['switches_per_trial'], 2) for v in vs]}")


def _rng(xs, fmt="{:.0f}"):
    return f"{fmt.format(min(xs))}–{fmt.format(max(xs))}"


def markdown(paths):
    rows, notes = [], []
    for path in paths:
        runs = _runs(path)
        seeds = sorted(runs)
        learner = runs[seeds[0]]["composite"]["settings"]["learner"]
        name = {"q": "Q", "sarsa-lambda": "Sarsa(λ)"}[learner]
        scales = list(runs[seeds[0]]["composite_by_learning"])
        for rule in runs[seeds[0]]["composite"]["by_choice"]:
            for n in scales:
                vs = [runs[s]["composite_by_learning"][n]["by_choice"].get(rule) for s in seeds]
                if any(v is None for v in vs):
                    continue
                g = [100 * v["gain"] for v in vs]
                perf = [v["performance"]["mean"] for v in vs]
                rows.append(
                    f"| {name} | {rule} | {int(n):,} | {np.mean(perf):.3f} ± {np.std(perf, ddof=1):.3f} | "
                    f"{np.mean(g):+.1f} ± {np.std(g, ddof=1):.1f} % | {sum(v['gain_ci_above'] for v in vs)}/{len(vs)} | "
                    f"{', '.join(f'{x:+.1f}' for x in g)} | "
                    f"{_rng([v['contexts_seen_while_learning'] for v in vs])} | "
                    f"{_rng([v['decision_states_while_learning'] for v in vs])} | "
                    f"{_rng([100 * v['rare_state_decisions'] for v in vs], '{:.1f}')} % | "
                    f"{_rng([v['median_learning_visits'] for v in vs])} | "
                    f"{_rng([v['decisions_per_trial'] for v in vs], '{:.1f}')} | "
                    f"{_rng([v['switches_per_trial'] for v in vs], '{:.2f}')} |")
                notes.append(f"* {name}, {rule}, {int(n):,}: " + "; ".join(
                    f"{v['paired_difference']['mean']:+.4f} [{v['paired_difference']['ci95'][0]:+.4f}, "
                    f"{v['paired_difference']['ci95'][1]:+.4f}]" for v in vs) + f" (mean gain {np.mean(g):+.2f} %)")
    print("| learner | rule | learning trials | performance | gain vs best controller | seeds with paired 95 % "
          "interval above 0 | per-seed gains (%) | context states met while learning | decision states | "
          "rare-state share of evaluation decisions | median learning visits | decisions per evaluation trial | "
          "switches per evaluation trial |")
    print("|---" * 13 + "|")
    print("\n".join(rows))
    print()
    print("\n".join(notes))


PAIRS = (("context", "reset-15nn"), ("context", "termination"))


def _values(pt, name):
    return pt["by_choice"][name] if name in pt["by_choice"] else pt["policies"][name]


def paired(paths):
    """Pairs rules of the same learner and scale across the given runs (one rule may come from one run,
    the other from another: the evaluation trials are the same, checked here trial by trial)."""
    from ctxfilter.experiments import paired_difference

    groups = {}                     # (learner, scale) -> seed -> {"policies": ..., "by_choice": ..., "base": ...}
    same = True
    for path in paths:
        runs = _runs(path)
        for s, r in runs.items():
            for n, c in r["composite_by_learning"].items():
                if "per_trial" not in c:
                    print(f"* {path} {n}: no per_trial field; skipped")
                    continue
                g = groups.setdefault((c["settings"]["learner"], n), {}).setdefault(
                    s, {"policies": c["per_trial"]["policies"], "by_choice": {},
                        "base": c["policies"][c["best_controller"]]["mean"]})
                same &= g["policies"] == c["per_trial"]["policies"]
                g["by_choice"].update(c["per_trial"]["by_choice"])
    print(f"per-trial values of every controller and reference identical across the runs, per seed: {same}")
    for (learner, n), by_seed in groups.items():
        name = {"q": "Q", "sarsa-lambda": "Sarsa(λ)"}[learner]
        seeds = sorted(by_seed)
        for a, b in PAIRS:
            if any(x not in g["by_choice"] and x not in g["policies"] for g in by_seed.values() for x in (a, b)):
                continue
            ds = [paired_difference(_values(by_seed[s], a), _values(by_seed[s], b)) for s in seeds]
            pts = [100 * d["mean"] / by_seed[s]["base"] for d, s in zip(ds, seeds)]   # points of the best controller
            above = sum(d["ci95"][0] > 0 for d in ds)
            below = sum(d["ci95"][1] < 0 for d in ds)
            print(f"* {name}, {a} − {b}, {int(n):,}: " + "; ".join(
                f"{d['mean']:+.4f} [{d['ci95'][0]:+.4f}, {d['ci95'][1]:+.4f}]" for d in ds)
                + f" — in points of the best controller's mean {', '.join(f'{x:+.1f}' for x in pts)} "
                f"(mean {np.mean(pts):+.2f}); interval above 0 on {above}/{len(ds)}, containing 0 on "
                f"{len(ds) - above - below}/{len(ds)}, below 0 on {below}/{len(ds)} (seeds {seeds})")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--markdown"]:
        markdown(sys.argv[2:])
    elif sys.argv[1:2] == ["--paired"]:
        paired(sys.argv[2:])
    else:
        main(sys.argv[1:])
