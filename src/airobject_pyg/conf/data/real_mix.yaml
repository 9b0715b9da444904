# Real labelled video mixed with the built-in data, for training: the 20 DAVIS-2016 training videos, optical-flow
# pseudo-tracks (grid-cell regions followed through clips of those same training videos, unlabelled), and the
# synthetic default's training videos. Validation: the 10 DAVIS-2016 validation videos with flow pseudo-tracks of
# them; test: their labelled objects (cross-video negatives: one object per video). davis2017_multi stays a held-out
# test set (python -m airobject_pyg.evaluate).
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
  # The epochs are chosen on the 10 validation videos' objects, on optical-flow pseudo-tracks of the same videos
  # (about 200 grid-cell regions, several per scene) and on the 103 pedestrians of the MOTS street video (every 4th
  # frame): 10 single objects give 10 positive pairs and no negative from their own scene, too few to tell epochs
  # apart (stage-2 epochs ranged 91-97 PR-AUC on them, and any ImageNet descriptor scores 100 there), grid cells are
  # not objects, and the pedestrians are real objects that look alike.
  val:
    _target_: airobject_pyg.data.splits.VideoUnion
    parts:
      - ${data.splits.test}
      - _target_: airobject_pyg.data.pretrain.FlowTracks
        root: ${paths.data_dir}/pretrain
        videos: ${data.splits.test}
        clip_len: 8
        step: 1
        max_clips: 3
        max_regions: 8
      - _target_: airobject_pyg.data.mots.MotsDataset
        root: ${paths.shared_data}/mots_0005
        every: 4
  # The reported development numbers: the labelled objects of the 10 validation videos only.
  test:
    _target_: airobject_pyg.data.davis.DavisDataset
    root: ${data.root}
    videos: ${paths.splits_dir}/davis2016_val.txt
# The role of each split in results.json: the test split's objects are part of the validation set that chooses the
# epochs, so what is reported on them is a validation number.
roles:
  test: val
