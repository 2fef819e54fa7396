"""``blfanbg bench``: hot paths measured beside their ceilings."""
