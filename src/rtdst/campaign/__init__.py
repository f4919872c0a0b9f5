"""Stage 7 — campaigns: many load cases of one system, run in parallel and resumable.

::

    campaign = load_campaign("campaign.toml")        # or paper_campaign()
    result = run_campaign(campaign, "runs/", scheduler=None, workers=2)
    result.done, result.failed                       # case ids; files in runs/<id>/
"""

from rtdst.campaign.paper import PAPER_PROGRAMME, paper_campaign
from rtdst.campaign.runner import (
    CampaignResult,
    expected_files,
    run_campaign,
    run_case,
    stored_record,
)
from rtdst.campaign.spec import (
    Campaign,
    Case,
    load_campaign,
    loads_campaign,
    validate_campaign,
)

__all__ = [
    "PAPER_PROGRAMME",
    "Campaign",
    "CampaignResult",
    "Case",
    "expected_files",
    "load_campaign",
    "loads_campaign",
    "paper_campaign",
    "run_campaign",
    "run_case",
    "stored_record",
    "validate_campaign",
]
