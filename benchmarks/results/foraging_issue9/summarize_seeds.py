"""Build the README's 5-seed table from the per-seed JSONs of this folder.

The JSONs are the outputs of ``python -m ctxfilter reproduce foraging --world W --seed S --json W-S.json``
(seeds 0-4, both worlds, the default settings) of the second attempt (issue 9).

    python benchmarks/results/foraging_issue9/summarize_seeds.py
"""
import json
from pathlib import Path

from ctxfilter.experiments import summarize
from ctxfilter.experiments.foraging import spread

HERE = Path(__file__).parent


def load(w):
    out = []
    for s in range(5):
        try:
            out.append(json.loads((HERE / f"{w}-{s}.json").read_text()))
        except FileNotFoundError:
            pass
    return out


def fmt_pd(vals):
    s = summarize(vals)
    return f"{s['mean']:+.3f} [{s['ci95'][0]:+.3f}, {s['ci95'][1]:+.3f}]"


res = {w: load(w) for w in ("static", "dynamic")}
ns = {w: len(r) for w, r in res.items()}
lines = []
lines.append(f"### Second attempt over seeds (static: seeds {', '.join(str(r['seed']) for r in res['static'])}; "
             f"dynamic: seeds {', '.join(str(r['seed']) for r in res['dynamic'])}; each run exactly as the default run "
             "above — 3,000 learning trials per composite, 1,000 test trials)")
lines.append("")
lines.append("Mean ± sd of the seeds' means; *paired* = mean over seeds of the per-seed paired difference to that "
             "seed's best component, with the Student-t 95 % interval of those per-seed means.")
lines.append("")
lines.append("| policy | static mean ± sd | static paired | dynamic mean ± sd | dynamic paired |")
lines.append("|---|---|---|---|---|")
rows = [("best component (per seed)", None), ("composite M2 / M4 (dwell-aware)", ""), ("first-order bank", "-first-order"),
        ("choice every tick", "-tick"), ("choice once per trial", "-termination"), ("no context", "-no-context"),
        ("selector: obs + dwell bucket", "-observation-dwell"), ("selector: obs + previous obs", "-previous-observation"),
        ("selector: obs + hidden state (reference)", "-hidden-state"), ("searching oracle", "oracle-search"),
        ("straight-hopping oracle", "oracle-straight")]
for label, suffix in rows:
    cells = []
    for rs in res.values():
        if suffix is None:
            means = [r["policies"][r["best_component"]]["mean"] for r in rs]
            s = summarize(means)
            cells += [f"{s['mean']:.3f} ± {s['std']:.3f}", "—"]
            continue
        name = (rs[0]["composite"] + suffix) if not suffix.startswith("oracle") else suffix
        means = [r["policies"][name]["mean"] for r in rs]
        s = summarize(means)
        pd = [r["paired_differences"][name]["mean"] for r in rs]
        cells += [f"{s['mean']:.3f} ± {s['std']:.3f}", fmt_pd(pd)]
    b = "**" if suffix == "" else ""
    lines.append(f"| {b}{label}{b} | " + " | ".join(f"{b}{c}{b}" if c != "—" else c for c in cells) + " |")
g = {}
for w, rs in res.items():
    sp = spread(rs)
    g[w] = sp
lines.append("| **gain per seed** | " + " | ".join(
    f"{', '.join(f'{100 * v:+.1f}' for v in g[w]['gain']['values'])} % (mean {100 * g[w]['gain']['mean']:+.1f} ± "
    f"{100 * g[w]['gain']['std']:.1f} %) | paired interval above 0 in {g[w]['paired_difference']['seeds_above_zero']} "
    f"of {ns[w]} seeds" for w in res) + " |")
lines.append("| composite's std smaller than the best component's | " + " | ".join(
    f"{g[w]['std_smaller']['seeds']} of {ns[w]} seeds | " for w in res) + " |")
sg = {w: [100 * r["diagnostics"]["selector_gain"]["hidden_state"] for r in rs] for w, rs in res.items()}
dm = {w: [100 * r["diagnostics"]["disagreement"]["mirror_merged"] for r in rs] for w, rs in res.items()}
lines.append("| diagnostic: hidden-state selector's gain per seed | " + " | ".join(
    f"{', '.join(f'{v:+.1f}' for v in sg[w])} % | " for w in res) + " |")
lines.append("| diagnostic: components' disagreement, mirror merged, per seed | " + " | ".join(
    f"{', '.join(f'{v:.1f}' for v in dm[w])} % | " for w in res) + " |")
print("\n".join(lines))
