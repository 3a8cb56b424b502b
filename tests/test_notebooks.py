"""Every notebook runs headless through papermill with its defaults (the smoke profile)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dgmap import manifest as mf
from dgmap.experiments import profiles

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("[0-9][0-9]_*.ipynb"))


@pytest.fixture(scope="session")
def kernel():
    from jupyter_client.kernelspec import KernelSpecManager

    if "dgmap" not in KernelSpecManager().find_kernel_specs():
        subprocess.run([sys.executable, "-m", "ipykernel", "install", "--sys-prefix", "--name", "dgmap"],
                       check=True, capture_output=True)
    return "dgmap"


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_clean_with_a_parameters_cell(path):
    nb = json.loads(path.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert all(not c["outputs"] and c["execution_count"] is None for c in code)
    tagged = [c for c in code if "parameters" in c["metadata"].get("tags", [])]
    assert len(tagged) == 1 and 'profile = "smoke"' in "".join(tagged[0]["source"])


def test_make_reproduce_smoke_runs_every_notebook_in_order(tmp_path, kernel):
    """The chain 01-10 as `make reproduce PROFILE=smoke` runs it (the smoke defaults of every
    notebook), into a temporary runs/ and data/ folder."""
    root = Path(__file__).resolve().parents[1]
    runs, data = tmp_path / "runs", tmp_path / "data"
    manifest = tmp_path / "data_manifest.json"  # every notebook records what it made into it
    done = subprocess.run(["make", "-C", str(root), "reproduce", "PROFILE=smoke", f"RUNS={runs}",
                           f"DATA={data}", f"PY={sys.executable}", f"NB_ARGS=-p manifest {manifest}"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    for path in NOTEBOOKS:
        assert (runs / path.name).exists() and any((runs / path.stem).iterdir()), path.stem
    stages = (runs / "stages.tsv").read_text().splitlines()
    assert [s.split("\t")[0] for s in stages] == [p.stem for p in NOTEBOOKS]
    assert (runs / "06_tables" / "tables.md").exists()
    assert "DG-MAP" in (runs / "06_tables" / "tables.md").read_text()
    assert (runs / "03_planner_walkthrough" / "walkthrough.rrd").stat().st_size > 0
    for model in ("single", "dual"):  # the fp16 checkpoint beside, not over, the fp32 weights
        trained = runs / "02_train_models" / f"{model}_smoke"
        fp16, fp32 = trained.with_suffix(".safetensors"), trained.with_name(f"{trained.name}-fp32.safetensors")
        assert 0 < fp16.stat().st_size < fp32.stat().st_size
    rows = json.loads((runs / "05_ablations" / "ablations.json").read_text())
    assert [r["setting"] for r in rows] == list(profiles.SMOKE.ablations.settings)
    assert all(r["setting"] in (runs / "06_tables" / "ablations.md").read_text() for r in rows)
    table4 = (runs / "07_pick_and_place" / "table4.md").read_text()
    assert "DG-MAP" in table4 and "Baseline-ED" in table4 and "0.890" in table4
    assert list((runs / "07_pick_and_place").glob("*.rrd"))
    names = {e["name"] for e in mf.entries(manifest)}
    assert {"dataset-single-s0", "checkpoint-dual-smoke", "tasks-test-smoke", "run-benchmark-dgmap-smoke",
            "run-benchmark-birrt-centralized-smoke", "run-ablations-smoke", "run-tables-smoke",
            "run-pickplace-dgmap-smoke", "run-table4-smoke"} <= names, names
    assert {"tasks-moving-smoke", "run-moving-smoke", "run-moving-measured-smoke", "run-teams-dgmap-smoke",
            "run-moving-sweep-smoke", "tasks-crowded-smoke"} <= names, names
    recorded = {(manifest.parent / e["path"]).resolve() for e in mf.entries(manifest)}
    written = {p.resolve() for p in runs.rglob("results.jsonl")}
    assert written and written <= recorded, sorted(map(str, written - recorded))  # every run of the chain
    assert mf.verify(manifest) == []
    table5 = (runs / "08_diffusion_ql" / "table5.md").read_text()
    row3 = next(line for line in table5.splitlines() if line.startswith("| 3 |"))
    assert "QL models" in table5 and "n/a" not in row3  # both models' 3-arm episodes ran
    assert "0.908" in (runs / "08_diffusion_ql" / "table5_pickplace.md").read_text()
    assert "| 3 |" in (runs / "08_diffusion_ql" / "paired.md").read_text()
    assert "control: scripted" in table4 and "control: no search" in table4
    suite = (runs / "09_beyond_the_paper" / "suite.md").read_text()
    assert all(name in suite for name in profiles.SMOKE.beyond.settings)
    assert (runs / "07_pick_and_place" / "table4-staggered.md").exists()
    several = (runs / "07_pick_and_place" / "table4-staggered-k3.md").read_text()
    assert "3 objects per arm" in several and "control: scripted, waits" in several
    assert "Paired against control: scripted, waits" in table4
    images = {p.stem: sum("image/png" in o.get("data", {}) for c in json.loads((runs / p.name).read_text())["cells"]
                          for o in c.get("outputs", [])) for p in NOTEBOOKS}
    assert all(images.values()), images          # every executed notebook shows a figure
    assert images["01_collect_data"] >= 3         # the layout, then the mesh world at start and goal
    for frames in ("03_planner_walkthrough/conflict_render.png", "04_benchmark/episode_frames.png",
                   "07_pick_and_place/filmstrip-paper.png"):
        assert (runs / frames).stat().st_size > 10_000, frames   # rendered frames of the mesh world
    moving = (runs / "10_moving_targets" / "moving.md").read_text()
    assert "DG-MAP" in moving and "ceiling" in moving and "reference" in (
        runs / "10_moving_targets" / "measured.md").read_text()
    assert (runs / "10_moving_targets" / "episode.rrd").stat().st_size > 0
    _a_restart_redoes_only_the_unfinished_stages(root, runs, data)


def _a_restart_redoes_only_the_unfinished_stages(root, runs, data):
    """After a run killed in stage 04 (no stamp for 04-08: a stage's stamp is written only when
    its notebook has finished), `make reproduce` runs 04-08 again and not 01-03; after a whole
    run it runs no notebook. Make's dry run says what it would do."""
    def planned():
        out = subprocess.run(["make", "-n", "-C", str(root), "reproduce", "PROFILE=smoke",
                              f"RUNS={runs}", f"DATA={data}", f"PY={sys.executable}"],
                             capture_output=True, text=True, check=True).stdout
        return [p.stem for p in NOTEBOOKS if f"papermill notebooks/{p.name}" in out]

    assert planned() == []
    later = ["04_benchmark", "05_ablations", "06_tables", "07_pick_and_place", "08_diffusion_ql",
             "09_beyond_the_paper", "10_moving_targets"]
    for stage in later:
        (runs / ".done" / stage).unlink()
    assert planned() == later
