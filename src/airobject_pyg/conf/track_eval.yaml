# python -m airobject_pyg.track_eval checkpoint=<stage-2 ckpt> val=<DAVIS root> val_split=<file> test=<DAVIS root>
# Association methods compared with TrackEval on real video (airobject_pyg.tracking.evaluation); thresholds chosen
# on the validation videos, the test videos scored once. Prints a markdown table and writes tracking.json in the
# run directory. Every value, video and annotation folder is checked first (airobject_pyg.checks).
defaults:
  - _self_
  - paths: default

# A stage-2 checkpoint (the temporal methods need its temporal encoder).
checkpoint: ???
# DAVIS-layout roots (JPEGImages/<video>, Annotations/<video>) of the validation and test videos; every video
# needs annotations.
val: ???
# A file of validation video names (default: every video of val).
val_split: null
test: ???
# Parts per video in the revisit protocol, >= 1.
segments: 3
device: cpu
bf16: false
# A run directory that holds a tracking.json is refused; true replaces it.
overwrite: false
print_config: false

hydra:
  run:
    dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
