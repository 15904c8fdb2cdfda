# The paper's simulation conditions (section 4): the UGV "was assumed to be a circle" (the disc the
# 280 x 260 mm body sweeps turning in place, 0.191 m), and the five distances are calculated from the
# geometry ("the distance in five directions needs to be calculated for each advance"): ideal rays and a
# perfect compass. Fusion is the paper's Eqs. 2-7; with ideal sensors it has nothing to fuse.
body: circle
sensors: ideal
fusion: paper
