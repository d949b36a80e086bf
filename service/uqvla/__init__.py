"""uqvla: epistemic uncertainty for flow-matching VLAs via velocity-field disagreement."""

__version__ = "0.1.0"
