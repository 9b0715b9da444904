# The DAVIS-2016 sample of ../shared/data (30 single-object videos) as a development split: 20 videos train, 10
# validate (src/airobject_pyg/splits/davis2016_{train,val}.txt). One object per video: use cross-video negatives,
# in training (stage*.module.negatives) and in evaluation (eval.negatives). The test split is the validation split:
# the reported development numbers; davis2017_multi stays the held-out test set (evaluate data=davis).
name: davis2016_split
root: ${paths.shared_data}/davis2016_train
splits:
  train:
    _target_: airobject_pyg.data.davis.DavisDataset
    root: ${data.root}
    videos: ${paths.splits_dir}/davis2016_train.txt
  val:
    _target_: airobject_pyg.data.davis.DavisDataset
    root: ${data.root}
    videos: ${paths.splits_dir}/davis2016_val.txt
  test: ${.val}
# The role of each split in results.json: the test split's objects are part of the validation set that chooses the
# epochs, so what is reported on them is a validation number.
roles:
  test: val
