# Paper Table 3: the 26 FNN parameters after the paper's training (two decimals, as printed).
# Same layout and units as table2.yaml. Copied verbatim, including two values that are likely typos:
#   sigma1 = 80.9 and sigma5 = 80.5, where the other distance widths read 80.19 / 80.20 (perhaps 80.19 and
#   80.15 were meant). They are kept as printed; nothing here corrects the paper.
c11: 9.95
c12: 90.04
c21: 9.91
c22: 90.10
c31: 9.90
c32: 90.10
c41: 9.91
c42: 90.10
c51: 9.91
c52: 90.10
c61: -80.60
c62: -40.60
c63: -0.50
c64: 40.50
c65: 80.60
sigma1: 80.9   # likely typo in the paper (80.19?), kept verbatim
sigma2: 80.19
sigma3: 80.20
sigma4: 80.19
sigma5: 80.5   # likely typo in the paper, kept verbatim
sigma6: 40
w1: -79.50
w2: -39.50
w3: -0.50
w4: 39.50
w5: 80.00
