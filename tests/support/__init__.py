"""Helpers of the correctness suite, one module a concern: gl (the skip), scenes, rays,
oracle (brute force and the compare), tiles (tile-list checks)."""
