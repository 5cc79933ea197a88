# One box of a task's partition, with the evidence the certificate checker re-checks.
uint8 CERTIFIED=0
uint8 FAILING=1
uint8 OPEN=2
float32[] lo            # 4 values: x0, vx, vy, p0
float32[] hi            # 4 values
uint8 status
float32[] missed        # FAILING: a serve (4 values) in the box that the policy misses
uint32 depth            # cuts from the task's box
uint32 landing_tick     # CERTIFIED: the tick every serve of the box lands on
uint8[] actions         # CERTIFIED: per tick before landing, the possible actions (1 Left, 2 Stay, 4 Right, summed)
float32[] anchor        # CERTIFIED by the relational method: the landing map (sign, shift); else empty
