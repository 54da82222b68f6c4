# The paper's vehicle behind a bad radio: from the start 2% loss and 5 ms
# +- 5 ms delay on every link; from 30 s to 40 s link 0 (the companion) loses
# 30% of frames with 40 ms delay, 20 ms jitter and 5% duplicates; from 60 s
# to 62 s link 0 is dead (longer than COM_OF_LOSS_T: the failsafe fires).
name: link-faults
initial:
  airborne: true
  position_ned_m: [0.0, 1.0, -0.5]
link_faults:
  loss: 0.02
  delay_ms: 5
  jitter_ms: 5
  duplicate: 0.0
events:
  - at_s: 30
    link: 0
    link_faults: {loss: 0.3, delay_ms: 40, jitter_ms: 20, duplicate: 0.05}
  - at_s: 40
    link: 0
    link_faults: {loss: 0.02, delay_ms: 5, jitter_ms: 5, duplicate: 0.0}
  - at_s: 60
    link: 0
    link_faults: {loss: 1.0}
  - at_s: 62
    link: 0
    link_faults: {loss: 0.02, delay_ms: 5, jitter_ms: 5, duplicate: 0.0}
