"""Replays a person can watch: version-2 game traces (`trace`), the self-contained HTML viewer
(`viewer`), and `python -m jaxrts.replay SOURCE --out game.html` (`__main__`). See
`docs/REPLAYS.md`."""
