"""The quickstart notebook runs end to end, and its similarity matrix is the one the package computes.

The notebook is executed with nbclient on the ``python3`` kernel that ipykernel provides (jupyter_client falls back
to ipykernel's built-in spec and runs it with this interpreter, so no user-installed kernelspec is needed). The
parameters are set by inserting a cell right after the notebook's ``parameters`` cell (the papermill convention);
the notebook writes its figures and ``similarity.json`` into its ``OUTPUT`` folder, which the tests read.

The reference matrix is computed by `reference_similarity`, run in the same kernel after the notebook (the imports
are paid once) from fresh objects: the training data path (`extract_frame`, the tracks' keypoint threshold) and a
model built from the package's config after ``torch.manual_seed(seed)``, none of the notebook's own code.
"""

from __future__ import annotations

import ast
import copy
import inspect
import json
from pathlib import Path

import numpy as np
import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "quickstart.ipynb"
DAVIS = Path(__file__).resolve().parents[2] / "shared" / "data" / "davis2017_multi"
FIGURES = ("masks.png", "graphs.png", "similarity.png")
PARAMETERS = {"DATA", "CHECKPOINT", "VIDEO", "FRAMES", "OUTPUT", "SEED"}
# Cell timeout; a whole run takes about 10 s on a 2-core CPU.
TIMEOUT_S = 300


def reference_similarity(data: str | None, seed: int, frames: tuple[int, int], path: str) -> None:
    """Write the objects and cosine similarities of two frames of the dataset's first video to ``path`` (JSON).

    Runs inside the notebook's kernel (its source is sent there), so it imports what it needs itself.

    Args:
        data: A DAVIS-layout folder, or None for the built-in tiny synthetic data.
        seed: Seed of the model's initialisation.
        frames: Two frame indices (negative ones count from the end).
        path: The JSON file to write: ``{"objects": [ids_a, ids_b], "similarity": [[...]]}``.
    """
    import json
    from pathlib import Path

    import torch
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from airobject_pyg.config import CONFIG_DIR
    from airobject_pyg.data.davis import DavisDataset
    from airobject_pyg.data.tracks import MIN_KEYPOINTS
    from airobject_pyg.features import extract_frame
    from airobject_pyg.sequence import collate, make_sequence

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("train", overrides=["data=synthetic_tiny" if data is None else "data=davis"])
    dataset = instantiate(cfg.data.splits.test) if data is None else DavisDataset(data)
    video = dataset.load(dataset.names()[0])
    torch.manual_seed(seed)
    model = instantiate(cfg.model.frame_model).eval()
    backend, builder = instantiate(cfg.features.backend), instantiate(cfg.graph)
    ids, descriptors = [], []
    for t in frames:
        points = extract_frame(backend, video.frames[t], (video.height, video.width))
        valid = [obj for obj in sorted(points) if len(points[obj]) >= MIN_KEYPOINTS]
        graphs = [builder.from_points(points[o].keypoints, points[o].descriptors, points[o].box) for o in valid]
        with torch.no_grad():
            out = model(collate([make_sequence([g], obj=o, video=0) for o, g in zip(valid, graphs)]))
        ids.append(valid)
        descriptors.append(out.descriptors)
    similarity = (descriptors[0] @ descriptors[1].T).tolist()
    Path(path).write_text(json.dumps({"video": video.name, "objects": ids, "similarity": similarity}))


def _parameters_cell(nb) -> int:
    tagged = [i for i, cell in enumerate(nb.cells) if "parameters" in cell.metadata.get("tags", [])]
    assert len(tagged) == 1, f"the notebook must have exactly one cell tagged 'parameters', found {len(tagged)}"
    return tagged[0]


def run_notebook(variants: dict[str, dict], reference_seeds: dict[str, int]) -> dict[str, tuple[str, dict, dict]]:
    """Execute the notebook once per variant, all in one kernel (one start-up and import cost).

    Each variant runs the whole notebook after ``%reset -f`` (an empty namespace, as in a fresh kernel), with its
    parameters in a cell inserted right after the ``parameters`` cell, then `reference_similarity`.

    Args:
        variants: Name -> parameters (``OUTPUT`` included).
        reference_seeds: Name -> the seed of the reference model.

    Returns:
        Name -> (the text the notebook printed, its ``similarity.json``, the reference).
    """
    nb = nbformat.read(NOTEBOOK, as_version=4)
    split = _parameters_cell(nb) + 1
    cells, ranges = [], {}
    for name, params in variants.items():
        injected = nbformat.v4.new_code_cell("\n".join(f"{k} = {v!r}" for k, v in params.items()))
        injected.metadata["tags"] = ["injected-parameters"]
        args = (params.get("DATA"), reference_seeds[name], params.get("FRAMES", (0, -1)))
        reference = Path(params["OUTPUT"]) / "reference.json"
        check = f"{inspect.getsource(reference_similarity)}\nreference_similarity(*{args!r}, {str(reference)!r})"
        start = len(cells) + 1
        reset = nbformat.v4.new_code_cell("%reset -f")
        cells += [reset, *copy.deepcopy(nb.cells[:split]), injected, *copy.deepcopy(nb.cells[split:])]
        ranges[name] = (start, len(cells))
        cells.append(nbformat.v4.new_code_cell(check))
    nb.cells = cells
    client = nbclient.NotebookClient(
        nb, kernel_name="python3", timeout=TIMEOUT_S, resources={"metadata": {"path": str(NOTEBOOK.parent)}}
    )
    client.execute()
    results = {}
    for name, (start, stop) in ranges.items():
        text = []
        for cell in nb.cells[start:stop]:
            for output in cell.get("outputs", []):
                assert output.output_type != "error", f"{name}: {output.ename}: {output.evalue}"
                if output.output_type == "stream" and output.name == "stdout":
                    text.append(output.text)
        out = Path(variants[name]["OUTPUT"])
        for figure in FIGURES:
            data = (out / figure).read_bytes()
            assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 5_000, f"{name}: {figure} is no real figure"
        summary = json.loads((out / "similarity.json").read_text())
        results[name] = ("".join(text), summary, json.loads((out / "reference.json").read_text()))
    return results


def check_run(text: str, summary: dict, reference: dict) -> None:
    """The notebook's summary is consistent, and its matrix is the reference's."""
    ids_a, ids_b = summary["objects"]
    sim = np.asarray(summary["similarity"])
    assert sim.shape == (len(ids_a), len(ids_b)) and len(ids_a) >= 2 and len(ids_b) >= 2
    assert f"similarity matrix {sim.shape}" in text
    assert np.all(np.abs(sim) <= 1 + 1e-5)
    assert summary["best_match"] == {str(a): ids_b[int(np.argmax(row))] for a, row in zip(ids_a, sim)}
    for ids, counts in zip((ids_a, ids_b), summary["keypoints"]):
        assert sorted(int(k) for k in counts) == ids and all(n >= 3 for n in counts.values())
    assert summary["video"] == reference["video"] and summary["objects"] == reference["objects"]
    np.testing.assert_allclose(sim, reference["similarity"], atol=1e-5)


def test_committed_notebook_is_clean_with_default_parameters():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, "commit the notebook with outputs cleared"
    tree = ast.parse(nb.cells[_parameters_cell(nb)].source)
    values = {t.id: ast.literal_eval(node.value) for node in tree.body for t in node.targets}
    assert set(values) == PARAMETERS
    assert values["DATA"] is None and values["CHECKPOINT"] is None and values["OUTPUT"] is None


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    """A temporary ``AIROBJECT_HOME`` for the generated data; the kernel inherits it from this process."""
    path = tmp_path_factory.mktemp("home")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("AIROBJECT_HOME", str(path))
        yield path


@pytest.fixture(scope="module")
def runs(home, tmp_path_factory):
    """The notebook with its default parameters (built-in data, no checkpoint, seed 0) and on the DAVIS sample
    (seed 3) when present, in one kernel."""
    root = tmp_path_factory.mktemp("notebook")
    variants = {"builtin": {"OUTPUT": str(root / "builtin")}}
    seeds = {"builtin": 0}
    if DAVIS.is_dir():
        variants["davis"] = {"DATA": str(DAVIS), "FRAMES": (0, 40), "SEED": 3, "OUTPUT": str(root / "davis")}
        seeds["davis"] = 3
    return run_notebook(variants, seeds)


def test_notebook_on_builtin_data_with_default_parameters(runs):
    text, summary, reference = runs["builtin"]
    assert "randomly initialised (seed 0)" in text
    assert summary["checkpoint"] is None and summary["frames"][0] == 0
    check_run(text, summary, reference)


@pytest.mark.skipif(not DAVIS.is_dir(), reason=f"the shared DAVIS sample {DAVIS} is absent")
def test_notebook_on_davis(runs):
    text, summary, reference = runs["davis"]
    assert "randomly initialised (seed 3)" in text
    assert summary["video"] == "dogs-jump" and summary["frames"] == [0, 40]
    assert summary["objects"] == [[1, 2, 3], [1, 2, 3]]
    check_run(text, summary, reference)


@pytest.mark.slow
def test_notebook_with_checkpoints(home, tmp_path):
    """Stage-1 and stage-2 checkpoints are loaded and their (stage-1) model is used: it was initialised with seed 7
    while the notebook's SEED stays 0, so the matrix must be that of the seed-7 model."""
    import lightning as L
    import torch
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import airobject_pyg
    from airobject_pyg.lightning.modules import FrameModule, SequenceModule

    with initialize_config_dir(config_dir=str(Path(airobject_pyg.__file__).parent / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=["data=synthetic_tiny"])
    made = {"features": OmegaConf.to_container(cfg.features), "graph": OmegaConf.to_container(cfg.graph), "data": "t"}
    frame_model = OmegaConf.to_container(cfg.model.frame_model, resolve=True)
    torch.manual_seed(7)
    stage1 = FrameModule(frame_model=frame_model, provenance=made)
    temporal = OmegaConf.to_container(cfg.model.temporal, resolve=True)
    stage2 = SequenceModule(frame_model=frame_model, temporal=temporal, provenance=made)
    stage2.load_frame_model(stage1.frame_model.state_dict())
    variants = {}
    for name, module in (("stage1", stage1), ("stage2", stage2)):
        trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu")
        trainer.strategy.connect(module)
        trainer.save_checkpoint(tmp_path / f"{name}.ckpt")
        variants[name] = {"CHECKPOINT": str(tmp_path / f"{name}.ckpt"), "OUTPUT": str(tmp_path / name)}

    runs = run_notebook(variants, {"stage1": 7, "stage2": 7})
    for name, cls in (("stage1", "FrameModule"), ("stage2", "SequenceModule")):
        text, summary, reference = runs[name]
        assert f"loaded {cls} from {variants[name]['CHECKPOINT']}" in text and "randomly initialised" not in text
        assert summary["checkpoint"] == variants[name]["CHECKPOINT"]
        check_run(text, summary, reference)
