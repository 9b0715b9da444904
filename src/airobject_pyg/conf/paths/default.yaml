# Where things live. Every path can be overridden on the command line, e.g. paths.cache_dir=/fast/disk.
root_dir: ${oc.env:AIROBJECT_HOME,${oc.env:HOME}/.cache/airobject_pyg}
# Generated datasets (the built-in synthetic default data).
data_dir: ${paths.root_dir}/data
# Extracted keypoint features, one folder per backend and its settings.
cache_dir: ${paths.root_dir}/features
# The real DAVIS samples beside the repository (../shared/data); only used by the davis data configs.
shared_data: ${oc.env:AIROBJECT_SHARED_DATA,${hydra:runtime.cwd}/../shared/data}
# The split files shipped with the package (src/airobject_pyg/splits/).
splits_dir: ${package_dir:}/splits
# This run's directory (checkpoints, results.json, pr_curve.png, logs).
output_dir: ${hydra:runtime.output_dir}
