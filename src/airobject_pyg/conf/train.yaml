# python -m airobject_pyg.train [experiment=<name>] [overrides...]
# Generates / reads the data, extracts keypoints, trains stage 1 (graph encoder + 2D head) and stage 2
# (temporal encoder on the frozen stage 1), evaluates on the test split and writes results.json + pr_curve.png.
defaults:
  - _self_
  - data: synthetic
  - features: sift
  - graph: delaunay
  - model: airobject
  - datamodule: default
  - trainer: cpu
  - callbacks: default
  - logger: csv
  - paths: default
  - eval: default
  - pretrain: none
  - experiment: null

seed: 0
# What a checkpoint must remember besides the networks to be evaluated later: how its inputs were made.
provenance:
  features: ${features}
  graph: ${graph}
  data: ${data.name}
# Print the composed config at start.
print_config: true

# Stage 1: the frame model on single frames (docs/METHOD.md 2).
stage1:
  # A stage-1 checkpoint to start from instead of training stage 1 (e.g. from an earlier run).
  checkpoint: null
  # Resume an interrupted stage-1 run from this checkpoint (e.g. <run>/checkpoints/stage1/last.ckpt).
  resume: null
  max_epochs: 8
  # Trainer arguments for this stage alone, over `trainer` (e.g. limit_train_batches: 0.25 for a shortened stage).
  trainer: {}
  # Stages 0 and 1: count the frame model's start as a candidate of the epoch choice, validated before training and
  # kept when no epoch beats it on the validation split (a model that starts at its floor, model=airobject_semantic,
  # then never ends below the floor; stage 1 never below stage 0's result). A random start is never a candidate.
  start_as_candidate: false
  # Stages 0 and 1: what chooses the epoch (and the start): frame, the frame model's own descriptor (the 2D
  # baseline); or mean, its mean over each sequence's frames (model.mean_name, the 3D baseline), what a TCN started
  # from the 2D head begins at (stage2.init_from_frame_head).
  monitor: frame
  # The stage's LightningModule; the networks, names and negatives come from the model and eval groups.
  module:
    _target_: airobject_pyg.lightning.modules.FrameModule
    _recursive_: false  # the networks are built inside the module, from their configs (kept in the checkpoint)
    _convert_: all
    frame_model: ${model.frame_model}
    name: ${model.frame_name}
    mean_name: ${oc.select:model.mean_name,null}
    negatives: ${eval.negatives}
    provenance: ${provenance}
    lr: 1.0e-4
    margin: 0.2
    # The paper's eq. 5: every negative pair, summed. The public code's form (hardest negative per row,
    # averaged) collapsed all frame descriptors onto one vector on the built-in data (README, "Faithfulness").
    hardest_negative: false
    reduction: sum
    sparse_weight: 0.1
    dense_weight: 0.1
    delta: 0.1
    # Negatives of the loss: within_video (the paper) or cross_video (every other object of the batch).
    train_negatives: within_video

# Stage 2: the temporal encoder over the frozen stage-1 model, on sequences of datamodule.seq_len frames.
stage2:
  resume: null
  max_epochs: 4
  trainer: {}
  # Start the TCN from the trained 2D head's map: stage 2 then begins at a node-weighted 3D baseline (bias 0), or
  # at the 3D baseline itself with model.temporal.normalize_frames (the head's bias too).
  # false keeps the paper's random initialisation.
  init_from_frame_head: false
  # With init_from_frame_head: count the start taken from the 2D head as a candidate of the epoch choice, validated
  # before training and kept when no epoch beats it on the validation split (never below the TCN's start there).
  # An encoder that cannot start from the head (SeqNet, ...) starts at random, which is no candidate.
  start_as_candidate: false
  module:
    _target_: airobject_pyg.lightning.modules.SequenceModule
    _recursive_: false
    _convert_: all
    # The frozen stage-1 network: the pipeline passes the one stage 1 was built with.
    frame_model: ${model.frame_model}
    temporal: ${oc.select:model.temporal,null}
    name: ${oc.select:model.name,null}
    frame_name: ${model.frame_name}
    mean_name: ${oc.select:model.mean_name,null}
    negatives: ${eval.negatives}
    provenance: ${provenance}
    lr: 1.0e-4
    margin: 0.2
    # The public code's form: the hardest negative of each row, averaged over pairs.
    hardest_negative: true
    reduction: mean
    train_negatives: within_video
    # Train from the frozen encoder's per-frame outputs, computed once (TCN, SLP, 3D baseline only): the same
    # loss and gradients at a fraction of the cost, so stage 2 can train long on a CPU.
    cached_features: false

hydra:
  run:
    dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
