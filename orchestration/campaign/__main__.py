"""``python -m orchestration.campaign`` (or ``python orchestration/campaign``)."""

from orchestration.campaign.cli import console_main

console_main()
