"""Data sets crobo makes itself (simulated, nothing downloaded): `clevr`."""
