"""Policies and trainers: heuristics, MAPPO variants, MADDPG."""
