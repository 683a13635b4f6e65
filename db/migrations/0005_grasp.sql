-- The grasp an action made (the reactive grasp: its corrections, in order, and its outcome),
-- as JSON; NULL for an action that grasps nothing, and in rows recorded before grasps were.

ALTER TABLE actions ADD COLUMN grasp TEXT;
