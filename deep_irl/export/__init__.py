"""Exports of learned rewards: cost maps for planners (:mod:`deep_irl.export.costmap`)."""
