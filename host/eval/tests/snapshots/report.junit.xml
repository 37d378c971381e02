<?xml version="1.0" encoding="UTF-8"?>
<testsuites name="hymes validate" tests="6" failures="2" errors="0" skipped="1" time="0.000">
  <testsuite name="hymes validate candidate.wasm" tests="6" failures="2" errors="0" skipped="1" time="0.000">
    <testcase classname="hymes.validate" name="load">
      <system-out>loads; implements hymes:program@0.3.0</system-out>
    </testcase>
    <testcase classname="hymes.validate" name="trust">
      <skipped message="no --trust: the artifact&apos;s signatures were not checked"/>
    </testcase>
    <testcase classname="hymes.validate" name="limits">
      <failure message="1 of 4 episodes ended by a program failure; first: transfer-butter-cheese-plate seed 8 (episode 3): trap at control step 12: wasm trap: unreachable &lt;in select&gt; &amp; &quot;more&quot;; fuel peak 120003 per call (0.24% of 50000000), 4000000 per episode (0.08% of 5000000000), memory peak 65536 bytes" type="limits">transfer-butter-cheese-plate seed 8 (episode 3): trap at control step 12: wasm trap: unreachable &lt;in select&gt; &amp; &quot;more&quot;</failure>
    </testcase>
    <testcase classname="hymes.validate" name="determinism">
      <system-out>the same digest when run again on its own: transfer-pudding-butter-cabinet seed 7, transfer-butter-cheese-plate seed 7</system-out>
    </testcase>
    <testcase classname="hymes.validate" name="scores">
      <system-out>TSR 0.500 (min 0.500), CSR 0.750 (min 0.000) over 4 episodes</system-out>
    </testcase>
    <testcase classname="hymes.validate" name="reference">
      <failure message="TSR 0.500 vs 1.000 for the reference current.wasm: regression 0.500 (max 0.100)" type="reference">transfer-pudding-butter-cabinet: TSR 0.500 vs reference 1.000
transfer-butter-cheese-plate: TSR 0.500 vs reference 1.000</failure>
    </testcase>
  </testsuite>
</testsuites>
