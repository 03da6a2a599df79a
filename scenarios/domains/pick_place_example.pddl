; Sorting two blocks from the middle table into the tray of their colour
; (scenarios/sorting.toml). Shortest plan, 4 actions:
;   (pick block_red table_middle) (place block_red tray_red)
;   (pick block_green table_middle) (place block_green tray_green)

(define (problem sort_two_blocks)
  (:domain pick_place)
  (:objects
    block_red block_green - movable
    table_middle - table
    tray_red tray_green - tray)
  (:init
    (on block_red table_middle)
    (on block_green table_middle)
    (handempty))
  (:goal (and
    (on block_red tray_red)
    (on block_green tray_green))))
