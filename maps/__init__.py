"""The shipped MicroRTS maps, installed as the package `jaxrts.maps` (pyproject.toml maps this
folder there), so `jaxrts.env.maps.load_map` finds them in an installed jaxrts as in a checkout."""
