-- Each frame's depth, as a depth camera at the eye measures it: PNG, 16-bit, millimetres along
-- the viewing axis (0 nothing seen). What `discovered` labels are made from. NULL in frames
-- collected before depth was kept (those frames have no discovered label).

ALTER TABLE frames ADD COLUMN depth {blob};
