# python -m airobject_pyg.memory command=build checkpoint=<ckpt> video=[<dir>,...] masks=[<masks>,...] memory=<file>
# python -m airobject_pyg.memory command=query checkpoint=<ckpt> memory=<file> video=<dir> masks=<masks> [k=5]
# An object memory across videos (airobject_pyg.tracking.memory). build tracks each video and stores every
# identity's descriptor with its video, identity, frames and first/last frame, in one file that records the
# checkpoint's SHA-1; query tracks each video and lists, for each of its identities, the k most similar objects of
# the memory (printed, and written to query.json in the run directory). Every value, input and the memory's
# checkpoint are checked before the first frame (airobject_pyg.checks.check_memory_config).
defaults:
  - _self_
  - tracker: default
  # As for track: the untrained methods' features without a checkpoint.
  - features: null
  - graph: null
  - paths: default

# build or query.
command: ???
# The memory file (e.g. objects.npz): written by build, read by query.
memory: ???
# One frames folder and one masks source, or lists of them, pair by pair (as for `track`).
video: ???
masks: ???
missing_masks: error
# exact (numpy) or faiss (exact inner-product index; pip install -e ".[tracking]").
index: exact
# query: matches listed per identity, >= 1.
k: 5
# build: an existing memory is refused; true replaces it (atomically, once the new memory is complete).
# query: a run directory that holds a query.json is refused; true replaces it.
overwrite: false
print_config: false

hydra:
  run:
    dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
