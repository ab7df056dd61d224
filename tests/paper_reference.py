"""Reference numbers typed in from the paper (independent of ftc): Table 1.

g is not printed; 9.81 reproduces the printed A_i.
"""

TABLE_1 = {
    "Jm": 3.7e-3,
    "Jl": 9.3e-2,
    "h": 1.55e-2,
    "m": 2.04e-1,
    "k": 1.8e-1,
    "Bv": 4.6e-3,
    "Ktau": 8e-2,
    "g": 9.81,
}
