# Stage 0 on any folder of your own images and videos (unlabelled: textured grid cells are the pseudo-objects):
#   python -m airobject_pyg.train pretrain=folder pretrain.root=/path/to/frames ...
defaults:
  - coco_davis
  - _self_
root: ???
data:
  name: pretrain_folder
  splits:
    train:
      sources:
        - _target_: airobject_pyg.data.pretrain.ImageFolder
          root: ${pretrain.root}
          # Every n-th frame of each video file.
          every: 10
