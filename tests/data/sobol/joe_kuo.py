"""Writes joe_kuo_8x1024.csv: points 1..1024 (after the origin) of the
unscrambled Sobol' sequence in 8 dimensions, from SciPy's Joe-Kuo direction
numbers (new-joe-kuo-6.21201), each value exactly (repr of a dyadic
rational). Not run by CI: `python tests/data/sobol/joe_kuo.py` with SciPy
installed regenerates the committed file; tests/sample.rs reads it."""

from pathlib import Path

import scipy
from scipy.stats import qmc

points = qmc.Sobol(d=8, scramble=False).random_base2(11)[1:1025]
out = Path(__file__).with_name("joe_kuo_8x1024.csv")
with out.open("w") as f:
    f.write(f"# scipy {scipy.__version__}, qmc.Sobol(d=8, scramble=False), points 1..1024\n")
    for row in points:
        f.write(",".join(repr(float(x)) for x in row) + "\n")
