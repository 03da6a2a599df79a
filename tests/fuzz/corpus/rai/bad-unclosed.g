a { shape:ssBox, size=[1 1 1 0], X=<t(1 2 3) }
