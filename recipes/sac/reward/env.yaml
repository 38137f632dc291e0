# The task's own reward, a reference (the door's is robosuite's shaped reward; the lap joint's is 1 on success).
name: env
kind: env
