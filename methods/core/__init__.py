"""Shared RL pieces (plain functions and small classes) that methods import."""
