# The best checkpoint by validation PR-AUC, the last epoch's checkpoint (to resume), a progress bar on every loop.
# Two ModelCheckpoints because Lightning's save_last writes last.ckpt only when a new best is saved: resuming from
# it would silently redo the epochs since. The pipeline points both at <run>/checkpoints/<stage>/.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  monitor: val/pr_auc
  mode: max
  save_last: false
  save_top_k: 1
  filename: "epoch{epoch:03d}-pr_auc{val/pr_auc:.4f}"
  auto_insert_metric_name: false
last_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  monitor: null
  save_top_k: 1
  filename: last
  enable_version_counter: false
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 10
