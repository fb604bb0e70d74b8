"""Monte Carlo and gain-sweep campaigns on Dask (``fleetctl sweep``)."""

from fleetctl.campaign.runner import CampaignOutcome, CampaignSpec, new_manifest, plan, run_campaign
from fleetctl.campaign.store import ResultStore
from fleetctl.campaign.vary import Vary, grid

__all__ = ["CampaignOutcome", "CampaignSpec", "ResultStore", "Vary", "grid", "new_manifest", "plan",
           "run_campaign"]
