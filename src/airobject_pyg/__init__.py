"""AirObject: temporally evolving graph embeddings for object identification, in PyTorch Geometric."""

from pathlib import Path

from omegaconf import OmegaConf

__version__ = "0.1.0"

PACKAGE_DIR = Path(__file__).resolve().parent
"""The installed package: its configs (``conf/``) and split files (``splits/``) travel with it."""

# ``${package_dir:}`` in the configs: the split files shipped with the package, for editable and wheel installs alike.
OmegaConf.register_new_resolver("package_dir", lambda: str(PACKAGE_DIR), replace=True)


def _gat_default(key: str):
    from airobject_pyg.nn.encoder import GAT_DEFAULTS  # on use: importing the package stays light

    return GAT_DEFAULTS[key]


# ``${gat_default:heads}`` in the graph layer configs: the GAT settings are written once, in nn/encoder.py.
OmegaConf.register_new_resolver("gat_default", _gat_default, replace=True)
