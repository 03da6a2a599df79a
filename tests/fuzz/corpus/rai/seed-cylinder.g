a { shape:cylinder, size=[0.4 0.1], X=<t(0 0 .2)> }
b (a) { shape:sphere, size=[.05], Q=<d(90 0 0 1)> }
