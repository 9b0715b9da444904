"""`python -m airobject_pyg.train [experiment=<name>]`: data -> keypoints -> [pre-training] -> stage 1 -> stage 2 ->
test results."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from .pipeline import train_and_evaluate


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    return train_and_evaluate(cfg)


if __name__ == "__main__":
    main()
