"""Campaigns: a release's acceptance matrix (scenarios x controllers x overrides) as sealed
LOCKSTEP runs, run locally N at once, resumable, with one report (``hil campaign``)."""
