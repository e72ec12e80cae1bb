"""A simulated SLCAN (Lawicel) serial adapter, and the host side of python-can's slcan driver."""
