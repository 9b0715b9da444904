# Real labelled video mixed with the built-in data, for training: the 20 DAVIS-2016 training videos, optical-flow
# pseudo-tracks (grid-cell regions followed through clips of those same training videos, unlabelled), random views
# of half the coco_mini images (their instances: 80 kinds of object, alike ones side by side) and the synthetic
# default's training videos. Validation: the 10 DAVIS-2016 validation videos' objects, views of the other half of
# coco_mini and the pedestrians of mots_0005; test: the DAVIS-2016 validation objects alone (cross-video negatives:
# one object per video). davis2017_multi stays a held-out test set (python -m airobject_pyg.evaluate).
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
      - ${data.coco_views.train}
      - _target_: airobject_pyg.data.synthetic.SyntheticDataset
        root: ${paths.data_dir}/synthetic
        split: train
        params: null
  # The epochs are chosen on the 10 validation videos' objects, on random views of coco_mini images that
  # training does not see (about 340 instances of 80 kinds, several per image) and on the 103 pedestrians of the
  # MOTS street video (every 4th frame). 10 single objects are too few to tell epochs apart (any ImageNet
  # descriptor scores 100 on them); the pedestrians alone are one kind of object in one street, and epochs chosen on
  # them and on flow-tracked grid cells (the recipe before) lost on the dogs and schoolgirls of DAVIS-2017.
  val:
    _target_: airobject_pyg.data.splits.VideoUnion
    parts:
      - ${data.splits.test}
      - ${data.coco_views.val}
      - _target_: airobject_pyg.data.mots.MotsDataset
        root: ${paths.shared_data}/mots_0005
        every: 4
  # The reported development numbers: the labelled objects of the 10 validation videos only.
  test:
    _target_: airobject_pyg.data.davis.DavisDataset
    root: ${data.root}
    videos: ${paths.splits_dir}/davis2016_val.txt
# Random views of the coco_mini images (data/pretrain: homography, photometry, occlusion), 4 per image: the even
# images for training, 100 of the odd ones for validation.
coco_views:
  train: &coco_views
    _target_: airobject_pyg.data.pretrain.HomographyViews
    root: ${paths.data_dir}/pretrain
    sources:
      - &coco_source
        _target_: airobject_pyg.data.pretrain.CocoImages
        annotations: ${paths.shared_data}/coco_mini/annotations/instances.json
        images: ${paths.shared_data}/coco_mini/images
        min_area: 1024
        part: [0, 2]
    views: 4
    seed: 0
    max_regions: 8
    min_region_pixels: 1024
    max_side: 640
  # 100 of the other half's images (about 340 objects): a validation pass over all of them took longer than a
  # training epoch on 2 CPU cores.
  val:
    <<: *coco_views
    sources:
      - <<: *coco_source
        part: [1, 2]
    limit: 100
# The role of each split in results.json: the test split's objects are part of the validation set that chooses the
# epochs, so what is reported on them is a validation number.
roles:
  test: val
