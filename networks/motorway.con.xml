<?xml version="1.0" encoding="UTF-8"?>
<!-- The lanes across the merge: the ramp's lane becomes the acceleration lane (merge lane
     0), the main lanes keep their place beside it (main0 lane i -> merge lane i+1 ->
     main1 lane i); the acceleration lane ends at m2 into main1's right lane (a lane drop:
     netconvert makes that link minor, state "m", so a vehicle still on the acceleration
     lane at its end yields to the right lane's traffic instead of being stuck). -->
<connections>
    <connection from="main0" to="merge" fromLane="0" toLane="1"/>
    <connection from="main0" to="merge" fromLane="1" toLane="2"/>
    <connection from="main0" to="merge" fromLane="2" toLane="3"/>
    <connection from="ramp1" to="merge" fromLane="0" toLane="0"/>
    <connection from="merge" to="main1" fromLane="0" toLane="0"/>
    <connection from="merge" to="main1" fromLane="1" toLane="0"/>
    <connection from="merge" to="main1" fromLane="2" toLane="1"/>
    <connection from="merge" to="main1" fromLane="3" toLane="2"/>
    <connection from="ramp0" to="ramp1" fromLane="0" toLane="0"/>
</connections>
