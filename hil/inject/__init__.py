"""Fault injection: the bench disturbs its own frames on a schedule (faults.md)."""
