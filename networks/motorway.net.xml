<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-16T18:40:50.481646+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="motorway.nod.xml"/>
        <edge-files value="motorway.edg.xml"/>
        <connection-files value="motorway.con.xml"/>
    </input>

    <output>
        <output-file value="motorway.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,-120.00,4000.00,0.00" origBoundary="0.00,-120.00,4000.00,0.00" projParameter="!"/>

    <edge id=":m1_0" function="internal">
        <lane id=":m1_0_0" index="0" speed="31.95" length="11.56" width="3.75" shape="1498.46,-1.96 1501.46,-13.12"/>
    </edge>
    <edge id=":m1_1" function="internal">
        <lane id=":m1_1_0" index="0" speed="36.11" length="3.00" width="3.75" shape="1498.47,-9.38 1501.46,-9.38"/>
        <lane id=":m1_1_1" index="1" speed="36.11" length="3.00" width="3.75" shape="1498.46,-5.62 1501.46,-5.62"/>
        <lane id=":m1_1_2" index="2" speed="36.11" length="3.00" width="3.75" shape="1498.46,-1.88 1501.46,-1.88"/>
    </edge>
    <edge id=":m2_0" function="internal">
        <lane id=":m2_0_0" index="0" speed="36.11" length="8.27" width="3.75" shape="1796.00,-13.12 1798.49,-12.54 1800.00,-11.25 1801.51,-9.96 1804.00,-9.38"/>
        <lane id=":m2_0_1" index="1" speed="36.11" length="8.27" width="3.75" shape="1796.00,-9.38 1804.00,-9.38"/>
        <lane id=":m2_0_2" index="2" speed="36.11" length="8.27" width="3.75" shape="1796.00,-5.62 1804.00,-5.62"/>
        <lane id=":m2_0_3" index="3" speed="36.11" length="8.27" width="3.75" shape="1796.00,-1.88 1804.00,-1.88"/>
    </edge>
    <edge id=":r1_0" function="internal">
        <lane id=":r1_0_0" index="0" speed="25.00" length="0.23" width="3.75" shape="1300.11,-13.14 1300.17,-13.12 1300.22,-13.12 1300.27,-13.11 1300.34,-13.11"/>
    </edge>

    <edge id="main0" from="m0" to="m1" priority="3">
        <lane id="main0_0" index="0" speed="36.11" length="1498.46" width="3.75" shape="0.00,-9.38 1498.47,-9.38"/>
        <lane id="main0_1" index="1" speed="36.11" length="1498.46" width="3.75" shape="0.00,-5.62 1498.46,-5.62"/>
        <lane id="main0_2" index="2" speed="36.11" length="1498.46" width="3.75" shape="0.00,-1.88 1498.46,-1.88"/>
    </edge>
    <edge id="main1" from="m2" to="m3" priority="3">
        <lane id="main1_0" index="0" speed="36.11" length="2196.00" width="3.75" shape="1804.00,-9.38 4000.00,-9.38"/>
        <lane id="main1_1" index="1" speed="36.11" length="2196.00" width="3.75" shape="1804.00,-5.62 4000.00,-5.62"/>
        <lane id="main1_2" index="2" speed="36.11" length="2196.00" width="3.75" shape="1804.00,-1.88 4000.00,-1.88"/>
    </edge>
    <edge id="merge" from="m1" to="m2" priority="3">
        <lane id="merge_0" index="0" speed="36.11" length="294.54" width="3.75" acceleration="1" shape="1501.46,-13.12 1796.00,-13.12"/>
        <lane id="merge_1" index="1" speed="36.11" length="294.54" width="3.75" shape="1501.46,-9.38 1796.00,-9.38"/>
        <lane id="merge_2" index="2" speed="36.11" length="294.54" width="3.75" shape="1501.46,-5.62 1796.00,-5.62"/>
        <lane id="merge_3" index="3" speed="36.11" length="294.54" width="3.75" shape="1501.46,-1.88 1796.00,-1.88"/>
    </edge>
    <edge id="ramp0" from="r0" to="r1" priority="1">
        <lane id="ramp0_0" index="0" speed="22.22" length="609.54" width="3.75" shape="700.33,-121.84 1300.11,-13.14"/>
    </edge>
    <edge id="ramp1" from="r1" to="m1" priority="1">
        <lane id="ramp1_0" index="0" speed="27.78" length="198.44" width="3.75" shape="1300.34,-13.11 1498.46,-1.96"/>
    </edge>

    <junction id="m0" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-11.25"/>
    <junction id="m1" type="priority" x="1500.00" y="0.00" incLanes="ramp1_0 main0_0 main0_1 main0_2" intLanes=":m1_0_0 :m1_1_0 :m1_1_1 :m1_1_2" shape="1501.46,0.00 1501.46,-15.00 1498.46,-3.84 1498.46,0.00">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0000" cont="0"/>
        <request index="2" response="0000" foes="0000" cont="0"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="m2" type="priority" x="1800.00" y="0.00" incLanes="merge_0 merge_1 merge_2 merge_3" intLanes=":m2_0_0 :m2_0_1 :m2_0_2 :m2_0_3" shape="1804.00,0.00 1804.00,-11.25 1800.94,-12.22 1799.06,-14.03 1797.82,-14.72 1796.00,-15.00 1796.00,0.00">
        <request index="0" response="0010" foes="0010" cont="0"/>
        <request index="1" response="0000" foes="0001" cont="0"/>
        <request index="2" response="0000" foes="0000" cont="0"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="m3" type="dead_end" x="4000.00" y="0.00" incLanes="main1_0 main1_1 main1_2" intLanes="" shape="4000.00,-11.25 4000.00,0.00"/>
    <junction id="r0" type="dead_end" x="700.00" y="-120.00" incLanes="" intLanes="" shape="700.00,-120.00 700.67,-123.69"/>
    <junction id="r1" type="priority" x="1300.00" y="-11.25" incLanes="ramp0_0" intLanes=":r1_0_0" shape="1300.23,-11.24 1300.44,-14.98 1299.77,-11.29 1299.94,-11.26 1300.00,-11.25 1300.13,-11.24">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>

    <connection from="main0" to="merge" fromLane="0" toLane="1" via=":m1_1_0" dir="s" state="M"/>
    <connection from="main0" to="merge" fromLane="1" toLane="2" via=":m1_1_1" dir="s" state="M"/>
    <connection from="main0" to="merge" fromLane="2" toLane="3" via=":m1_1_2" dir="s" state="M"/>
    <connection from="merge" to="main1" fromLane="0" toLane="0" via=":m2_0_0" dir="s" state="m"/>
    <connection from="merge" to="main1" fromLane="1" toLane="0" keepClear="0" via=":m2_0_1" dir="s" state="M"/>
    <connection from="merge" to="main1" fromLane="2" toLane="1" keepClear="0" via=":m2_0_2" dir="s" state="M"/>
    <connection from="merge" to="main1" fromLane="3" toLane="2" keepClear="0" via=":m2_0_3" dir="s" state="M"/>
    <connection from="ramp0" to="ramp1" fromLane="0" toLane="0" via=":r1_0_0" dir="s" state="M"/>
    <connection from="ramp1" to="merge" fromLane="0" toLane="0" via=":m1_0_0" dir="s" state="M"/>

    <connection from=":m1_0" to="merge" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":m1_1" to="merge" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":m1_1" to="merge" fromLane="1" toLane="2" dir="s" state="M"/>
    <connection from=":m1_1" to="merge" fromLane="2" toLane="3" dir="s" state="M"/>
    <connection from=":m2_0" to="main1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":m2_0" to="main1" fromLane="1" toLane="0" dir="s" state="M"/>
    <connection from=":m2_0" to="main1" fromLane="2" toLane="1" dir="s" state="M"/>
    <connection from=":m2_0" to="main1" fromLane="3" toLane="2" dir="s" state="M"/>
    <connection from=":r1_0" to="ramp1" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
