Frame table1 { shape:ssBox, X=<T t(2 0 .6)>, size=[1 2 .1 .02], color=[.3 .3 .3] fixed, contact }
block (table1) { shape:ssBox, Q=<t(0 0 .1)>, size=[.1 .1 .1 .01], color=[1 0 0], logical={object} }
