"""Detection campaigns: thousands of randomised co-simulations on ``dask.distributed``.

A campaign file (:mod:`.campaign_file`) defines a base scenario and grids and distributions
over its parameters; :mod:`.sampling` expands it into seeded run specifications with stable
ids; :mod:`.driver` runs them on a Dask cluster (:mod:`.worker` is the task) and records
each in a resumable table (:mod:`.table`); :mod:`.analysis` turns the rows into detection
and false-alarm rates, ROC, delays, isolation and the effect of model mismatch, which
:mod:`.plots` draws and :mod:`.report` writes as ``campaign.md``; :mod:`.cli` is
``cosim campaign``.
"""

from .campaign_file import Campaign, load_campaign, parse_campaign
from .driver import CampaignRun, dask_client, run_campaign
from .sampling import RunSpec, expand

__all__ = ["Campaign", "CampaignRun", "RunSpec", "dask_client", "expand", "load_campaign", "parse_campaign",
           "run_campaign"]
