"""Ensemble members: the policy protocol, the default policy and adapters."""
