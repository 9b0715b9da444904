# The default: a laptop or CI CPU.
_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
max_epochs: 1
precision: 32-true
log_every_n_steps: 10
num_sanity_val_steps: 0
enable_progress_bar: true
deterministic: false
default_root_dir: ${paths.output_dir}
# Checkpoints written to a temporary file and moved into place: a full disk or a kill never leaves a truncated
# last.ckpt under a valid name.
plugins:
  - _target_: airobject_pyg.lightning.resume.AtomicCheckpointIO
