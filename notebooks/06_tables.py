# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: dgmap (.venv)
#     language: python
#     name: dgmap
# ---

# %% [markdown]
# # 06 · Tables
#
# Everything that goes into the README's results section, from the runs of notebooks 04 and 05:
# Tables 1 and 2 of the paper with the paper's numbers in brackets beside ours, every method's
# average success with Wilson intervals, steps and planning latency, the ablations, and the time
# each stage of `make reproduce` took.

# %% tags=["parameters"]
profile = "smoke"
data_dir = "data/smoke"
out_dir = "runs/smoke/06_tables"
runs_dir = ""              # "" = the folder above out_dir (runs/<profile>)
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
import json
from pathlib import Path

from IPython.display import Image, Markdown, display

from dgmap import manifest as mf
from dgmap.experiments import profiles, tables

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
runs = Path(runs_dir) if runs_dir else out.parent
results = sorted((runs / "04_benchmark").glob("*/results.jsonl"))
print("results:", [str(p) for p in results])
written = tables.render(results, out) if results else []
record_in = profiles.get(profile).manifest(manifest)
if record_in and results:
    mf.record(record_in, f"run-tables-{profile}", "run", out / "tables.md")
if results:
    display(Markdown((out / "tables.md").read_text()))
    display(Image(str(out / "success_vs_arms.png")))
    if (out / "latency_vs_arms.png").exists():
        display(Image(str(out / "latency_vs_arms.png")))

# %%
abl = runs / "05_ablations" / "ablations.json"
if abl.exists():
    table = tables.ablation_table(json.loads(abl.read_text()))
    (out / "ablations.md").write_text(table)
    display(Markdown(table))
stages = runs / "stages.tsv"
if stages.exists():
    display(Markdown(tables.stage_table(stages)))
