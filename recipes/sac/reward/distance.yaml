# The paper's hand-crafted baseline: -gamma ||x - x_g|| (gamma: the task's distance_gamma unless set).
name: distance
kind: distance
