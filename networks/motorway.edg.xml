<?xml version="1.0" encoding="UTF-8"?>
<!-- main: 3 lanes of 3.75 m, 36.11 m/s (130 km/h); ramp: 1 lane, 22.22 m/s (80 km/h) up
     to the merge; merge: the 3 lanes plus the acceleration lane (SUMO index 0) -->
<edges>
    <edge id="main0" from="m0" to="m1" numLanes="3" width="3.75" speed="36.11" priority="3"/>
    <edge id="ramp0" from="r0" to="r1" numLanes="1" width="3.75" speed="22.22" priority="1"/>
    <edge id="ramp1" from="r1" to="m1" numLanes="1" width="3.75" speed="27.78" priority="1"/>
    <edge id="merge" from="m1" to="m2" numLanes="4" width="3.75" speed="36.11" priority="3"/>
    <edge id="main1" from="m2" to="m3" numLanes="3" width="3.75" speed="36.11" priority="3"/>
</edges>
