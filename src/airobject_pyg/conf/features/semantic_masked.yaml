# features=semantic with the masked crop embeddings too (the crop_masked floor and tracking method): twice the crop
# work, its own feature cache.
defaults:
  - semantic
  - override crops: lite2_masked
  - _self_
