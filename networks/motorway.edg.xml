<?xml version="1.0" encoding="UTF-8"?>
<!-- main0, merge, main1: 3 lanes of 3.75 m, 36.11 m/s (130 km/h), lanes to the right of
     the edge line y = 0 (SUMO index 0 = rightmost, centre y = -9.375); merge: the 3 lanes
     plus the 300 m acceleration lane as SUMO index 0 (centre y = -13.125).
     ramp0, ramp1: 1 lane of 3.75 m, 22.22 m/s (80 km/h). ramp1's shape ends at the main
     carriageway's right edge (1500, -11.25), not at node m1 (1500, 0): its lane then
     runs straight into the acceleration lane, parallel to the main lanes, and junction m1
     is a straight 3 m continuation of all four lanes. -->
<edges>
    <edge id="main0" from="m0" to="m1" numLanes="3" width="3.75" speed="36.11" priority="3"/>
    <edge id="ramp0" from="r0" to="r1" numLanes="1" width="3.75" speed="22.22" priority="1"/>
    <edge id="ramp1" from="r1" to="m1" numLanes="1" width="3.75" speed="22.22" priority="1"
          shape="1300.0,-11.25 1500.0,-11.25"/>
    <edge id="merge" from="m1" to="m2" numLanes="4" width="3.75" speed="36.11" priority="3"/>
    <edge id="main1" from="m2" to="m3" numLanes="3" width="3.75" speed="36.11" priority="3"/>
</edges>
