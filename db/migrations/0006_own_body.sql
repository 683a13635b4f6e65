-- The pixels the robot's self-model took for its own body at each capture (PNG, 0/255), when
-- the job's session watched itself (`self_motion` labels remove them). NULL in frames of jobs
-- that did not, and in frames collected before the self-model was kept.

ALTER TABLE frames ADD COLUMN own_body {blob};
