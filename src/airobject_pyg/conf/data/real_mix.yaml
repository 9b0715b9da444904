# Real labelled video mixed with the built-in data, for training: the 20 DAVIS-2016 training videos, optical-flow
# pseudo-tracks (grid-cell regions followed through clips of those same training videos, unlabelled), and the
# synthetic default's training videos. Validation and test: the 10 DAVIS-2016 validation videos (cross-video
# negatives: one object per video). davis2017_multi stays a held-out test set (python -m airobject_pyg.evaluate).
name: real_mix
root: ${paths.shared_data}/davis2016_train
splits:
  train:
    _target_: airobject_pyg.data.splits.VideoUnion
    parts:
      - _target_: airobject_pyg.data.davis.DavisDataset
        root: ${data.root}
        videos: ${paths.splits_dir}/davis2016_train.txt
      - _target_: airobject_pyg.data.pretrain.FlowTracks
        root: ${paths.data_dir}/pretrain
        videos:
          _target_: airobject_pyg.data.davis.DavisDataset
          root: ${data.root}
          videos: ${paths.splits_dir}/davis2016_train.txt
        clip_len: 8
        step: 1
        max_clips: 3
        max_regions: 8
      - _target_: airobject_pyg.data.synthetic.SyntheticDataset
        root: ${paths.data_dir}/synthetic
        split: train
        params: null
  val:
    _target_: airobject_pyg.data.davis.DavisDataset
    root: ${data.root}
    videos: ${paths.splits_dir}/davis2016_val.txt
  test: ${.val}
