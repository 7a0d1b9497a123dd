"""The quickstart of docs/guide/python.md: the paper's Figure 2 and the
best trunnion/recoil layouts, from Python. Run from the repository's root:

    python python/examples/quickstart.py
"""

import backlash

# Figure 2: the backlash angle for three gear stiffnesses, both formulations.
fig2 = backlash.run("studies/fig2_stiffness.json")  # in memory: nothing written
print(fig2.expectations.select("id", "bore_moment", "holds"))  # the paper's claims, judged
print(fig2.cases.select("bore_moment", "k", "abs_max", "frequency_hz"))
backlash.plot(fig2, "fig2.svg", color="k", panel="bore_moment")

# One case, and the layouts ranked by their worst |γ| over k and ζ.
print(backlash.simulate(k=2e7)["gamma_exit"])
layouts = backlash.run("studies/layouts.json", out="results-py")
print(backlash.rank(layouts, by="abs_max", group=("e", "d"), per=("bore_moment",)).head(5))
