"""3-D view of a run in the browser (viser): `ground log view FILE` (replay) and `ground view` (live).

Data flows: a source (`track.track_from_store` for a .tlog through its columnar cache, `live.LiveState` for
the GCS link) fills a `track.Track` of time-indexed samples in the spec's frames (world NWU, body FLU);
`scene.Scene` draws one sample (body, rotors, arm, tip, contact plane, force arrows, trajectories) and the
side panel (plots, mode, arming, contact); `replay` and `live` are the two servers around them.
"""
