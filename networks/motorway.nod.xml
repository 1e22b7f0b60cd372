<?xml version="1.0" encoding="UTF-8"?>
<!-- A motorway with an on-ramp, hand-written (networks/build.py builds it; see
     networks/README.md). The main carriageway's edge line is y = 0 (its left edge), the
     lanes lie to its right: m0 (x = 0) .. m1 (x = 1500, the merge: the ramp's lane becomes
     the acceleration lane) .. m2 (x = 1800, the acceleration lane ends) .. m3 (x = 4000).
     The ramp: r0 .. r1 rising at 2.7 deg, then parallel beside the main carriageway from
     r1 to m1 (its edge line at y = -11.25, the main carriageway's right edge). -->
<nodes>
    <node id="m0" x="0.0" y="0.0"/>
    <node id="m1" x="1500.0" y="0.0"/>
    <node id="m2" x="1800.0" y="0.0"/>
    <node id="m3" x="4000.0" y="0.0"/>
    <node id="r0" x="700.0" y="-40.0"/>
    <node id="r1" x="1300.0" y="-11.25"/>
</nodes>
