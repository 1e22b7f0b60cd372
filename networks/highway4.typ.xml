<!-- Edge type of both networks of sumo_formation: 4 lanes of 5.0 m, 33.33 m/s (120 km/h).
     spreadType="center": the edge line (node to node, or the edge shape) is the middle of
     the carriageway, i.e. the boundary between SUMO lanes 1 and 2; lane centres lie at
     -7.5 (index 0, rightmost), -2.5 (1), +2.5 (2), +7.5 m (3) to the left of it. -->
<types>
    <type id="highway4" numLanes="4" speed="33.33" width="5.0" priority="10" spreadType="center"/>
</types>
