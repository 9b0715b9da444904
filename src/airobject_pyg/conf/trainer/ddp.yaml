# Many GPUs and machines: Lightning's DDP. Set devices per node and num_nodes (launch one process per node,
# e.g. with torchrun or SLURM; Lightning reads the cluster environment).
defaults:
  - gpu
  - _self_
devices: -1
num_nodes: 1
strategy: ddp
sync_batchnorm: true
# Our VideoBatchSampler shards each epoch's batches by rank itself (and the validation loader its items), so
# Lightning must not wrap it in a DistributedSampler.
use_distributed_sampler: false
