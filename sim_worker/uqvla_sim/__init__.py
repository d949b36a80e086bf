"""Simulation workers for uqvla: tasks, scripted experts, episode runners, executors.

Depends on the client SDK only, never on the service's model code.
"""
