"""Execution: run store and executors."""
