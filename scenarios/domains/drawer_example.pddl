; Clear one cup from the table into the drawer and leave the drawer closed.
; Shortest plan, 6 actions (the paper's sequence):
;   (take_knob) (open_drawer) (pick cup table1) (drop cup) (take_knob) (close_drawer)

(define (problem clear_cup)
  (:domain drawer)
  (:objects
    cup - movable
    table1 - table)
  (:init
    (on cup table1)
    (handempty))
  (:goal (and
    (in-drawer cup)
    (not (drawer-open)))))
