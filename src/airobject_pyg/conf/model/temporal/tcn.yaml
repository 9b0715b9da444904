# AirObject's temporal encoder: kernel-1 Conv1d over all nodes of the sequence, mean, L2 (pooled first, same function).
_target_: airobject_pyg.nn.temporal.TCN
d_o: ${model.encoder.d_o}
# true: pool per frame, L2 each frame, then the mean over frames (beyond the paper; experiment=airobject_real).
normalize_frames: false
