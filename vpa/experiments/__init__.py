"""Experiments: named pipelines (data, models, evaluation) that run stage by stage.

    vpa.experiments.demo   the demo: record, train, evaluate on block-wall
"""
