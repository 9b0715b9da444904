"""`track`, `memory` and `track_eval` (issue 18): one factory builds their model, so bf16 reaches it; no entry
point imports another."""

from __future__ import annotations

import ast
from pathlib import Path

import cv2
import torch
from conftest import compose_config
from test_reliability_data import boxes, textured

import airobject_pyg
from airobject_pyg.tracking.factory import load_model, make_tracker

ENTRY_POINTS = ("train", "evaluate", "extract", "report", "track", "memory", "track_eval")


def test_bf16_reaches_the_frame_model(checkpoint, tmp_path, tiny_home):
    image = cv2.cvtColor(textured(0), cv2.COLOR_BGR2GRAY)
    seen = []
    for bf16 in (False, True):
        overrides = [f"checkpoint={checkpoint}", "video=x", "masks=y", f"bf16={str(bf16).lower()}"]
        tracker = make_tracker(compose_config("track", overrides, tmp_path / "o", tiny_home))
        assert tracker.describer.bf16 is bf16 and load_model(checkpoint, bf16=bf16).describer.bf16 is bf16
        hook = tracker.describer.frame_model.register_forward_pre_hook(
            lambda module, args: seen.append((torch.is_autocast_enabled("cpu"), torch.get_autocast_dtype("cpu")))
        )
        observed = tracker.observe(image, list(boxes(2).values()))
        hook.remove()
        assert all(o is not None for o in observed)
    assert [enabled for enabled, _ in seen] == [False, True] and seen[1][1] == torch.bfloat16


def test_no_entry_point_imports_another():
    package = Path(airobject_pyg.__file__).parent
    for name in ENTRY_POINTS:
        imported = set()
        for node in ast.walk(ast.parse((package / f"{name}.py").read_text())):
            if isinstance(node, ast.ImportFrom):
                base = "airobject_pyg" + (f".{node.module}" if node.module else "") if node.level else node.module
                imported |= {base} | {f"{base}.{alias.name}" for alias in node.names}
            elif isinstance(node, ast.Import):
                imported |= {alias.name for alias in node.names}
        others = {f"airobject_pyg.{other}" for other in ENTRY_POINTS if other != name}
        assert not imported & others, f"{name}.py imports the entry point(s) {sorted(imported & others)}"
