# python -m airobject_pyg.ablate hydra.run.dir=<sweep> [variants.tcn.runs=[<run>,...]] [variants.seqnet.runs=[...]]
# The paper's ablations (Tables 2-5) on the real recipe, for every seed: the recipe's own run (variant `tcn`), whose
# stage-1 model every temporal variant shares (they train stage 2 only), whose stage-0 weights the graph variant
# starts its own stage 1 from; the SeqNet baseline's run; then every run's evaluations, each at every sequence length:
# <sweep>/<variant>/seed<k>/eval/<evaluation>_<negatives>/results.json. A run whose evaluations are all written is
# skipped, so the same command resumes an interrupted sweep. The tables:
#   python -m airobject_pyg.report <sweep>/*/seed*/eval/* --spread --metrics pr_auc --out <sweep>
defaults:
  - _self_
  - paths: default

seeds: [0, 1, 2]
# Overrides of conf/train.yaml every training run starts from (the variant's come after them, then the seed).
recipe: [experiment=airobject_real]
# Each variant's `frame` says where its frame model (stages 0-1) comes from:
#   base:   the recipe itself, its own stages 0-1-2 (exactly one variant); the others start from its checkpoints
#   shared: the base run's stage-1 model of the same seed, frozen; only stage 2 trains
#   stage0: its own stage 1 (its input differs), started from the base run's stage-0 weights, then stage 2
#   own:    its own stages 0-1-2 (other networks)
# `overrides` (of the recipe) make the variant; `runs` (one per seed, in seeds order; null for a seed trained here)
# are finished runs to evaluate instead of training here: run folders with checkpoints/<stage>/ (for the base variant
# also a run that stopped after stage 1, or a stage-1 .ckpt: its stage 2 is then trained here).
# The encoders that read every node (attention, temporal GAT, unique features) train, validate and are evaluated from
# one node cache per seed and split (lightning/frame_cache.py, NodeFeatureCache: every node's x_s and x_l, float16,
# on disk), built by the first of them; the pooled encoders from the frame cache, as the base run. To fit the sweep
# on 2 CPU cores (budget 3 h) some runs are shortened, each where it says so: the node readers to one of the recipe's
# 6 stage-2 epochs, the complete graph's stages, SeqNet's stage 2.
variants:
  # AirObject as the recipe trains it: the frame-normalised TCN (docs/METHOD.md 5).
  tcn:
    frame: base
    overrides: []
    runs: null
  # The paper's TCN: the mean over all nodes of the sequence (paper Table 4's "all features"; the TCN inside the
  # attention, GAT and unique-features variants).
  tcn_nodes:
    frame: shared
    overrides: [model/temporal=tcn, model.name=airobject_paper_tcn]
    runs: null
  attention_tcn:
    frame: shared
    overrides:
      - model/temporal=attention_tcn
      - model.name=airobject_attention_tcn
      - stage2.max_epochs=1
    runs: null
  slp:
    frame: shared
    overrides: [model/temporal=slp, model.name=airobject_slp]
    runs: null
  # The temporal GAT in a 256-wide bottleneck, whose output map starts at zero (the start is its TCN's). At full width
  # its [E, 2048] messages over 16 sequences of 4 frames of real objects (about 160,000 edges) need gigabytes.
  gat:
    frame: shared
    overrides:
      - model/temporal=gat
      - model.temporal.width=256
      - model.name=airobject_gat
      - stage2.max_epochs=1
      # Validated and evaluated on chunks of 4 frames: its k nearest nodes by x_L (2048 wide) over a whole half,
      # tens of thousands of nodes, made one validation batch take over 12 min on 2 CPU cores.
      - datamodule.eval_seq_len=4
    seq_len: [4]
    runs: null
  concat_slp_seqnet:
    frame: shared
    overrides:
      - model/temporal=concat_slp_seqnet
      - model.name=airobject_concat_slp_seqnet
    runs: null
  # Paper Table 4: nodes merged by dominant location; compare with tcn_nodes (the same TCN over all nodes).
  unique_features:
    frame: shared
    overrides:
      - model/temporal=unique_features
      - model.name=airobject_unique_features
      - stage2.max_epochs=1
    runs: null
  # Paper Table 2: fully connected object graphs. The graph is the frame model's input, so stage 1 trains again (from
  # the Delaunay run's stage 0 where it has one; the recipe has none), with the graph attention computed densely
  # (gat_complete: the same layer, without GATConv's per-edge messages). Its own names for its 2D and 3D rows.
  # Real objects average 83 keypoints (95% under 240), where a frame costs the same as on Delaunay edges (python
  # benchmarks/topology.py, side by side); shortened to fit the sweep (28-30 min a seed in full): stage 1 over half
  # of its training batches, stage 2 for 2 of the recipe's 6 epochs.
  complete_graph:
    frame: stage0
    overrides:
      - graph=complete
      - model/encoder/conv=gat_complete
      - model.name=airobject_complete_graph
      - model.frame_name=2d_baseline_complete_graph
      - model.mean_name=3d_baseline_complete_graph
      - ++stage1.trainer.limit_train_batches=0.5
      - stage2.max_epochs=2
    runs: null
  # NetVLAD (stage 1, chosen by its own score: it has no mean) and SeqNet (stage 2) trained the same way (the real
  # recipe's baselines). NetVLAD's stage 1 is cheap (a quarter of its epoch took 42 s on 2 CPU cores); SeqNet's 85M
  # weights (4096 x 32 clusters x 648) make a stage-2 epoch about 4 min: shortened to 2 of the recipe's 6 epochs.
  seqnet:
    frame: own
    overrides: [model=seqnet, stage1.monitor=frame, stage2.max_epochs=2]
    runs: null

# Where every run is evaluated: overrides of conf/evaluate.yaml (the checkpoint's own features and graph), and the
# negatives to score. `val`: the recipe's validation split (398 objects: the DAVIS-2016 validation objects, views of
# unseen COCO images, the mots_0005 pedestrians), the set that chose every epoch; `davis2017_multi`: held out.
evaluations:
  val:
    overrides: [data=real_mix, split=val]
    negatives: [within_video, cross_video]
  davis2017_multi:
    overrides: [data=davis]
    negatives: [within_video, cross_video]
# Frames per descriptor, every evaluation (paper Table 3); null: one descriptor per half.
seq_len: [1, 2, 4, 8, 16, null]
print_config: true

hydra:
  run:
    dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
