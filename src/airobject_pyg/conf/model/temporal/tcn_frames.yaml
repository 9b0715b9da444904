# The real recipe's TCN (model=airobject_real): each frame's nodes pooled as the 2D head pools them, mapped by the
# kernel-1 convolution, L2-normalised, then the mean over frames (beyond the paper; docs/METHOD.md 5).
defaults:
  - tcn
  - _self_

normalize_frames: true
