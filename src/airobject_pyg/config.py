"""The config edge: the OmegaConf resolvers the package's YAML configs use, and the configs' folder.

Importing this module registers the resolvers (`register_resolvers`); the entry points, `airobject_pyg.checks` and
`airobject_pyg.pipeline` import it, and so does any code of a user that composes the configs itself (the notebook:
``from airobject_pyg.config import CONFIG_DIR``). The library modules never do: ``import airobject_pyg.nn`` loads no
OmegaConf and no Hydra.

- ``${package_dir:}``: the installed package's folder (`airobject_pyg.PACKAGE_DIR`), where the split files shipped
  with it live, for editable and wheel installs alike.
- ``${gat_default:<key>}``: a graph attention setting of `airobject_pyg.nn.encoder.GAT_DEFAULTS`, so that the conv
  configs do not write those values a second time.
"""

from __future__ import annotations

from typing import Any

from omegaconf import OmegaConf

from airobject_pyg import PACKAGE_DIR

CONFIG_DIR = PACKAGE_DIR / "conf"
"""The Hydra configs (``initialize_config_dir(config_dir=str(CONFIG_DIR))``; the repository's ``conf/`` links here)."""


def _gat_default(key: str) -> Any:
    from airobject_pyg.nn.encoder import GAT_DEFAULTS  # on use: composing a config does not import torch

    return GAT_DEFAULTS[key]


def register_resolvers() -> None:
    """Register ``package_dir`` and ``gat_default`` with OmegaConf (idempotent: a second call replaces them)."""
    OmegaConf.register_new_resolver("package_dir", lambda: str(PACKAGE_DIR), replace=True)
    OmegaConf.register_new_resolver("gat_default", _gat_default, replace=True)


def resolved(cfg: Any) -> Any:
    """A config node as plain, resolved containers (what a checkpoint's hyperparameters can hold); anything else as
    it is."""
    return OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else cfg


register_resolvers()
