; Table clearing with a Toyota HSR (the paper's drawer scenario): objects on a table are put
; away into a drawer that the robot first has to open, using its one gripper for both the
; drawer knob and the objects, and the drawer must be closed again at the end.
;
; The gripper holds at most one thing: an object, the knob, or nothing (`handempty`).
; Opening leaves the drawer open and lets go of the knob, so the robot can then pick objects
; and drop them in; to close the drawer it takes the knob again. The paper's plan for one
; object is a valid (and the shortest) plan here:
;   take_knob, open_drawer, pick ?o ?s, drop ?o, take_knob, close_drawer
;
; Types: `movable` are the graspable objects, `surface` what they stand on (tables).

(define (domain drawer)
  (:requirements :strips :typing :negative-preconditions)

  (:types
    movable surface - object
    table - surface)

  (:predicates
    (on ?o - movable ?s - surface)   ; ?o rests on ?s
    (holding ?o - movable)           ; ?o is in the gripper
    (handempty)                      ; the gripper holds nothing
    (holding-knob)                   ; the gripper holds the drawer knob
    (drawer-open)                    ; the drawer is pulled open
    (in-drawer ?o - movable))        ; ?o lies in the drawer

  ; take_knob: grasp the drawer knob; the gripper must be empty.
  ; Used both before opening and before closing the drawer.
  (:action take_knob
    :parameters ()
    :precondition (handempty)
    :effect (and (holding-knob)
                 (not (handempty))))

  ; open_drawer: pull the closed drawer open by its knob, then let go of the knob.
  ; Afterwards the drawer is open and the gripper is empty.
  (:action open_drawer
    :parameters ()
    :precondition (and (holding-knob) (not (drawer-open)))
    :effect (and (drawer-open)
                 (handempty)
                 (not (holding-knob))))

  ; close_drawer: push the open drawer shut by its knob, then let go of the knob.
  ; Afterwards the drawer is closed and the gripper is empty.
  (:action close_drawer
    :parameters ()
    :precondition (and (holding-knob) (drawer-open))
    :effect (and (handempty)
                 (not (drawer-open))
                 (not (holding-knob))))

  ; pick ?o off ?s: the gripper must be empty and ?o must be on ?s.
  ; Afterwards the robot holds ?o, which is no longer on ?s.
  (:action pick
    :parameters (?o - movable ?s - surface)
    :precondition (and (handempty) (on ?o ?s))
    :effect (and (holding ?o)
                 (not (on ?o ?s))
                 (not (handempty))))

  ; place ?o on ?s: put the held ?o down on a surface (to make room, or to re-grasp).
  (:action place
    :parameters (?o - movable ?s - surface)
    :precondition (holding ?o)
    :effect (and (on ?o ?s)
                 (handempty)
                 (not (holding ?o))))

  ; drop ?o: let the held ?o fall into the drawer, which must be open.
  ; Afterwards ?o is in the drawer and the gripper is empty.
  (:action drop
    :parameters (?o - movable)
    :precondition (and (holding ?o) (drawer-open))
    :effect (and (in-drawer ?o)
                 (handempty)
                 (not (holding ?o)))))

;; problem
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
