"""Sharded processing of `convert` and `label` on HF datatrove (local executor or Slurm).

See docs/scale.md. `config` (``ScaleConfig``, the ``--scale.*`` flags) has no heavy imports;
`steps` holds the datatrove pipeline steps and `executors` builds and runs the executors.
"""
