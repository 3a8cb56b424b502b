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
# # 04 · The baselines: a behaviour clone, then DAgger on the expert
#
# The paper's Baseline-LD and Baseline-ED are Ha et al.'s decentralised LSTM policy trained with
# SAC and expert demonstrations for hundreds of millions of steps. The kit's stand-ins learn the
# same architecture from the kit's expert (the centralized BiRRT), in two parts:
#
# * **round 0** clones the expert's demonstrations (`baseline-ld-bc` / `baseline-ed-bc`, planners
#   of their own in notebook 04's benchmark, so DAgger's effect is visible);
# * each **DAgger round** rolls the current policy out (mixed with the expert by a decaying beta)
#   on training-seed tasks of its arm counts (LD 1-2, ED 1-4), labels every state it visits with
#   the centralized BiRRT's first step from there (at margin 0 where the 5 mm margin refuses a
#   state near a contact), adds them to the data and fine-tunes on.
#
# The best round on held-out tasks becomes `baseline-ld` / `baseline-ed`. The rounds' table goes
# beside each checkpoint (`<checkpoint>.dagger.json`). This is a stage of its own so that its
# minutes are visible in the stage table (cpu: about 20 on 2 cores, docs/baselines.md).

# %% tags=["parameters"]
profile = "smoke"          # smoke (the shipped cpu baselines, no training) | cpu | paper
data_dir = "data/smoke"    # the expert datasets of notebook 01 (data_dir/single, data_dir/multi)
out_dir = "runs/smoke/04_baselines"
checkpoints_dir = ""       # empty: the shipped checkpoints/ folder
checkpoints_profile = None  # which baselines: baseline_*_<checkpoints_profile>.pt (None: the profile's)
train_baselines = None     # clone + DAgger on data_dir (None: the profile's; smoke only shows the shipped ones)
manifest = None            # None: the profile's (cpu, paper: the kit's data_manifest.json); "": none

# %%
from pathlib import Path

import matplotlib.pyplot as plt
from IPython.display import Markdown, display

from dgmap.experiments import benchmark, dagger, profiles
from dgmap.viz import plots

out = Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
ckpt = Path(checkpoints_dir) if checkpoints_dir else profiles.shipped_checkpoints()
prof = profiles.get(profile)
checkpoints_profile = checkpoints_profile or prof.models
train_baselines = prof.ships if train_baselines is None else train_baselines
print(prof.baselines)

# %% [markdown]
# ## 1. Clone, then DAgger (or the shipped ones)

# %%
paths = benchmark.checkpoint_paths(ckpt, checkpoints_profile)
curves = dagger.prepare_baselines(data_dir, paths, prof, train_baselines, prof.manifest(manifest))

# %% [markdown]
# ## 2. The rounds
#
# Held-out success per arm count after each round (round 0 is the clone), the labelled states
# and the minutes. The number of rounds of each profile is read from this curve.

# %%
for name, table in curves.items():
    display(Markdown(f"**{name}**, chosen round {table['chosen_round']}\n\n"
                     + dagger.rounds_table(table["rounds"])))
if curves:
    fig = plots.plot_dagger({name: table["rounds"] for name, table in curves.items()})
    fig.savefig(out / "dagger_rounds.png", dpi=120, bbox_inches="tight")
    plt.show()
