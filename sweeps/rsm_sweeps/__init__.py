"""Campaigns of `rsm-hil` lockstep simulations on Ray, and NMPC weight tuning with Ray Tune.

- `python -m rsm_sweeps run TRIALS --address local|auto|ray://HOST:PORT --out RESULTS`:
  every trial of a trial list (`rsm-hil sweep plan`) as one Ray task (one CPU), each calling
  `rsm-hil sweep run TRIALS --index I --out -`; the results file is the one
  `rsm-hil sweep run --jobs N` writes (one line per trial, sorted by index, resumable).
- `python -m rsm_sweeps tune TUNE.toml`: Ray Tune with Optuna over the NMPC weights; the
  best configuration is written as a TOML file `rsm-hil run` accepts.
"""

__version__ = "0.1.0"
