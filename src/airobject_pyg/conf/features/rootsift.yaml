# RootSIFT: OpenCV SIFT with each descriptor L1-normalised and square-rooted (unit L2 norm; dot product = Hellinger
# kernel). Same keypoints as features=sift; its own cache.
defaults:
  - sift
  - _self_
name: rootsift
backend:
  root_sift: true
