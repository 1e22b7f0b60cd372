<?xml version="1.0" encoding="UTF-8"?>
<!-- the main lanes keep their place beside the acceleration lane (merge lane 0), which
     ends at m2 into the right lane -->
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
