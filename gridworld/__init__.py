"""Lightweight grid tasks (Predator-Prey, Traffic Junction) as batched numpy cores.

This package does not import :mod:`imanet_sumo`; it depends only on numpy,
gymnasium and pettingzoo.
"""
