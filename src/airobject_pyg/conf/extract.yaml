# Extract and cache keypoint features: python -m airobject_pyg.extract data=<name> data.root=<dir> features=<backend>
defaults:
  - _self_
  - data: synthetic
  - features: sift
  - paths: default

# Splits of `data.splits` to extract; those the data config lacks are skipped.
splits: [train, val, test]
# An unreadable frame image (missing, truncated, undecodable): "error" stops with its name, "skip" extracts the
# frame as one with no objects (a warning each, counted).
bad_frames: error
# A share of the videos, for several jobs filling one cache (a cluster array job: shard=$SLURM_ARRAY_TASK_ID
# num_shards=<n>); null takes RANK / WORLD_SIZE under torchrun, else every video.
shard: null
num_shards: null
# Progress bars over videos and frames.
progress: true
