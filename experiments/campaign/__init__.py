"""The one campaign engine every long experiment runs on.

A campaign is a list of :class:`Job` s: plain functions with their arguments, the jobs whose
values they need, and where their value lives, either cached files (:class:`Artifact`, e.g. a
dataset shared by many cells) or one record in the append-only :class:`Ledger` (a cell, a
trial). :func:`run_jobs` runs every job whose inputs are ready, on a local process pool, inline,
or on a Ray cluster (:mod:`experiments.campaign.runners`); it skips records already in the
ledger and artifacts already on disk, so an interrupted campaign resumes where it stopped, and
SIGTERM / SIGINT shut its workers down within seconds.

An experiment driver (:mod:`experiments.figure_4_5`, :mod:`experiments.table_4_1`) is then a
config dataclass, its job functions, and one function listing its jobs. Where later jobs follow
from earlier records (Figure 4.5's reported cells, once its selection seed has chosen), that
function lists the jobs known so far and the driver runs them through :func:`run_growing`, which
lists them again after each new record, so a job a record adds runs in its place in the order.
"""

from experiments.campaign.artifacts import Artifact, resolve
from experiments.campaign.config import CampaignConfig, CampaignError, ClusterError, deferred_checks
from experiments.campaign.engine import (CHECKPOINT_DIR, EARLIER_COST, CampaignRun, Job, checkpoint_path, fit_cache_beside,
                                         run_growing, run_jobs, whole_cost,
                                         with_earlier_cost)
from experiments.campaign.ledger import Ledger, fingerprint, jsonable, project_commit, read_records
from experiments.campaign.runners import check_reachable, make_runner

__all__ = [
    "CHECKPOINT_DIR", "EARLIER_COST", "Artifact", "CampaignConfig", "CampaignError", "CampaignRun", "ClusterError", "Job", "Ledger",
    "check_reachable", "checkpoint_path", "deferred_checks", "fingerprint", "fit_cache_beside", "jsonable", "make_runner", "project_commit", "read_records",
    "resolve", "run_growing", "run_jobs", "whole_cost", "with_earlier_cost",
]
