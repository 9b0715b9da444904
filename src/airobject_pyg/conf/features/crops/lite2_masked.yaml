# lite2 with the masked crop too (crop_embedding and crop_masked): twice the crop work.
defaults:
  - lite2
  - _self_
masked: true
