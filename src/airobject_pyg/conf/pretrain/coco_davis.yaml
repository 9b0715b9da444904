# Stage 0, self-supervised pre-training (the paper pre-trained its encoder on COCO image pairs): random views
# (homography, photometry, occlusion) of real images. Regions: COCO's instance masks, and textured grid cells of
# the DAVIS-2016 *training* videos' frames (unlabelled: their masks are not used). Two views of a region are a
# positive pair; the other regions of the batch are negatives. Stage 1 continues from the weights kept here
# (the epoch with the best PR-AUC on the main data's validation split).
max_epochs: 4
resume: null
# A stage-0 checkpoint to start stage 1 from instead of pre-training here (e.g. <run>/checkpoints/stage0/<best>.ckpt
# of a run whose frame model has the same networks: the graph ablation reuses the Delaunay run's stage 0).
checkpoint: null
# Overrides of stage1.module for this stage.
module:
  train_negatives: cross_video
# Overrides of the datamodule for this stage: batches of two images' regions (all views of up to 8 regions each).
datamodule:
  batch_size: 32
  videos_per_batch: 2
data:
  name: pretrain_coco_davis
  splits:
    train:
      _target_: airobject_pyg.data.pretrain.HomographyViews
      root: ${paths.data_dir}/pretrain
      sources:
        - _target_: airobject_pyg.data.pretrain.CocoImages
          annotations: ${paths.shared_data}/coco_mini/annotations/instances.json
          images: ${paths.shared_data}/coco_mini/images
          min_area: 1024
        - _target_: airobject_pyg.data.pretrain.VideoFrames
          dataset:
            _target_: airobject_pyg.data.davis.DavisDataset
            root: ${paths.shared_data}/davis2016_train
            videos: ${paths.splits_dir}/davis2016_train.txt
          every: 4
          use_masks: false
      views: 2
      seed: 0
      max_regions: 8
      min_region_pixels: 1024
      max_side: 640
      grid: [3, 4]
      min_corners: 12
      limit: null
