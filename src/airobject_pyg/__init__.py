"""AirObject: temporally evolving graph embeddings for object identification, in PyTorch Geometric.

Importing the package (or any of its library modules: `airobject_pyg.nn`, `airobject_pyg.features`, ...) does not
touch the config system; the OmegaConf resolvers the YAML configs use are registered by `airobject_pyg.config`, which
the entry points and whoever composes the configs import.
"""

from pathlib import Path

__version__ = "0.1.0"

PACKAGE_DIR = Path(__file__).resolve().parent
"""The installed package: its configs (``conf/``) and split files (``splits/``) travel with it."""
