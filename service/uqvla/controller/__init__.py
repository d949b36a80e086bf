"""Acquisition controller (Algorithm 1) and the experiment runner (calibration, active, failure).

from uqvla.controller import load_config, run_experiment, write_reports
report = run_experiment(load_config("configs/smoke.yaml"), "runs/smoke")
"""

from uqvla.controller.config import ExperimentConfig, load_config
from uqvla.controller.experiment import run_experiment
from uqvla.controller.reports import write_reports

__all__ = ["ExperimentConfig", "load_config", "run_experiment", "write_reports"]
