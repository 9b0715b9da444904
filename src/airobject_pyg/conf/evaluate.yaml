# python -m airobject_pyg.evaluate checkpoint=<ckpt> data=davis data.root=<dir> [eval.negatives=cross_video]
#   [eval.seq_len=[1,2,4,8,16,null]]
# Evaluates a trained model (a stage-1 or stage-2 checkpoint) on the test split (or `split`) of any dataset the
# readers know, and writes results.json + pr_curve.png into the run directory.
# Keypoint backend and graph builder: none given = the ones the checkpoint was trained with (recommended).
# Giving one (features=sift, graph=delaunay) uses it, after checking it matches the checkpoint's descriptor width.
defaults:
  - _self_
  - data: davis
  - features: null
  - graph: null
  - datamodule: default
  - paths: default
  - eval: default

checkpoint: ???
# The split of `data.splits` to evaluate: test, or val for a recipe's validation set (experiment=airobject_real's
# `data=real_mix split=val`); results.json labels it by its role (`data.roles`).
split: test
seed: 0
print_config: false
# bf16 autocast for the encoders (CPU with AMX, or GPU).
bf16: false
device: cpu

hydra:
  run:
    dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
