# CSV metrics under the run directory (no network needed); a resumed run appends to its stage's metrics.csv.
_target_: airobject_pyg.lightning.resume.AppendingCSVLogger
save_dir: ${paths.output_dir}
name: logs
