# Paper Table 2: initial values of the 26 FNN parameters, also the plain fuzzy controller's parameters.
#   c_i1 / c_i2: centres of the N / F shoulders of distance d_i (Eqs. 8-9), in the distance unit (cm by default)
#   c_61 .. c_65: centres of the bearing sets L, LF, FR, RF, R (Eq. 10) [deg]
#   sigma_1 .. sigma_5: width of the N/F pair of distance d_i; sigma_6: width of the bearing sets [deg]
#   w_1 .. w_5: output singletons (FNN, Eq. 13) or centres of the output sets (Mamdani) TL, TLF, ST, TRF, TR [deg]
c11: 10
c12: 90
c21: 10
c22: 90
c31: 10
c32: 90
c41: 10
c42: 90
c51: 10
c52: 90
c61: -80
c62: -40
c63: 0
c64: 40
c65: 80
sigma1: 80
sigma2: 80
sigma3: 80
sigma4: 80
sigma5: 80
sigma6: 40
w1: -80
w2: -40
w3: 0
w4: 40
w5: 80
