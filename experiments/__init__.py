"""Runnable studies (uecd_best, ablations, multimap, bc, tournament): each a script with a
`main()`, configured by files in `experiments/configs/`."""
