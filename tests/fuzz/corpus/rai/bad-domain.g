QUIT
WAIT

FOL_World{
  hasWait=false
}
DecisionRule pick {
 X, Y
}
