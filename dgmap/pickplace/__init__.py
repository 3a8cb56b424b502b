"""The paper's application: four UR5 arms pick objects off the floor into one shared tote
(Table 4). ``assets`` writes the gripper, tote and object URDFs; ``scene`` simulates them;
``cycle`` is one arm's state machine; ``run`` runs trials with any planner."""
