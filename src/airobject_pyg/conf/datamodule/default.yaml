# Object sequences for both stages and the evaluation view (the data's splits are passed in by the entry point).
_target_: airobject_pyg.lightning.datamodule.VideoObjectDataModule
name: ${data.name}
backend: ${features.backend}
cache_dir: ${paths.cache_dir}
# An unreadable frame image: "error" stops with its name; "skip" extracts it as a frame with no objects.
bad_frames: error
builder: ${graph}
# Samples per training batch.
batch_size: 16
# Videos a training batch draws from, in equal chunks. 1: the paper's batches (negatives: the video's other
# objects). More: single-object videos get negatives, and BatchNorm's batch statistics in training come closer to
# the running averages used at test time (a one-video batch is far from the data's mean).
videos_per_batch: 1
# Stage-2 training windows (the authors' sampler): seq_len frames, dilation frames skipped between them,
# a new window every stride frames (null: windows do not overlap).
seq_len: 4
dilation: 0
stride: null
min_keypoints: 3
eval_seq_len: null
eval_batch_size: ${eval.batch_size}
num_workers: 0
seed: ${seed}
