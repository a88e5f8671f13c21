"""Self-contained experiment scripts (``python -m sb3_uduc.experiments.<name>``), e.g. the cart-pole study."""
