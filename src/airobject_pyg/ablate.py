"""`python -m airobject_pyg.ablate hydra.run.dir=<sweep> [variants.<name>.runs=[...]]`: the paper's ablations on the
real recipe, seed by seed (``conf/ablate.yaml``), one results folder per variant, seed and evaluation."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from .pipeline import run_sweep


@hydra.main(config_path="conf", config_name="ablate", version_base="1.3")
def main(cfg: DictConfig) -> list[Path]:
    return run_sweep(cfg)


if __name__ == "__main__":
    main()
