"""Experiments: named pipelines (data, models, evaluation) that run stage by stage.

    vpa.experiments.spec     experiment files (experiments/*.toml): schema, presets, --set
    vpa.experiments.runner   run_experiment: record → build → train → eval → report, resumable
    vpa.experiments.demo     the demo (experiments/demo.toml): ``vpa demo``
"""
