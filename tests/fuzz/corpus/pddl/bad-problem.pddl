; Pick and place for a one-armed mobile manipulator (the PR2 sorting scenario,
; scenarios/sorting.toml): movable objects go from surface to surface, where tables and
; trays are both surfaces.
;
; Only the order of the actions is fixed here. Where the robot stands, how it grasps and
; where on a surface an object ends up are decided by the keyframe and path optimisation,
; and the reachability costs guide the search among these symbolic plans.
;
; Types: `movable` are the things the gripper can hold (the scene's [[object]]s); `surface`
; are the things they stand on, refined into `table` and `tray`. (`object` is PDDL's root
; type, so the graspable things need a name of their own.)

(define (domain pick_place)
  (:requirements :strips :typing)

  (:types
    movable surface - object
    table tray - surface)

  (:predicates
    (on ?o - movable ?s - surface)   ; ?o rests on ?s
    (holding ?o - movable)           ; ?o is in the gripper
    (handempty))                     ; the gripper holds nothing

  ; pick ?o off ?s: the gripper must be empty and ?o must be on ?s.
  ; Afterwards the robot holds ?o, which is no longer on ?s.
  (:action pick
    :parameters (?o - movable ?s - surface)
    :precondition (and (handempty) (on ?o ?s))
    :effect (and (holding ?o)
                 (not (on ?o ?s))
                 (not (handempty))))

  ; place ?o on ?s: the robot must be holding ?o.
  ; Afterwards ?o is on ?s and the gripper is empty again.
  (:action place
    :parameters (?o - movable ?s - surface)
    :precondition (holding ?o)
    :effect (and (on ?o ?s)
                 (handempty)
                 (not (holding ?o)))))

;; problem
(define (problem q) (:domain pick_place) (:objects b - nosuchtype) (:init (on b b)) (:goal (forall (?x) (on ?x ?x))))