"""The plant and its models: physical parameters (Table 1), the T-S fuzzy model (section 4.1),
the MJCF plant in MuJoCo (the "true" plant) and how the disturbance R d enters it.
"""
