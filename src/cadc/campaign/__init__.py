"""Campaigns (docs/guide/campaigns.md): Monte Carlo studies of many paired flights, locally or on
Dask.

:func:`load_campaign` reads and checks a campaign file, :func:`run_campaign` flies it (resumable,
in batches written as they finish), :func:`summarize` computes ``summary.json``. Figures and the
HTML report are in :mod:`cadc.report.campaign` (used by the command line only).
"""

from cadc.campaign.run import CampaignOutcome, collect, flight_rows, run_campaign
from cadc.campaign.spec import Campaign, CampaignPlan, Vary, builtin_campaigns, load_campaign
from cadc.campaign.summary import summarize

__all__ = [
    "Campaign",
    "CampaignOutcome",
    "CampaignPlan",
    "Vary",
    "builtin_campaigns",
    "collect",
    "flight_rows",
    "load_campaign",
    "run_campaign",
    "summarize",
]
