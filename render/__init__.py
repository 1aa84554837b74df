"""Mitsuba 3 renderer, label passes, image and video writers. Consumes scenes; knows nothing of SAGA."""
