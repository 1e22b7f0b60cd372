<?xml version="1.0" encoding="UTF-8"?>
<!-- A motorway with an on-ramp: three 3.75 m lanes, a 300 m acceleration lane after the
     merge at m1 (x = 1500 m), 130 km/h. Build: see networks/README.md. -->
<nodes>
    <node id="m0" x="0.0" y="0.0"/>
    <node id="m1" x="1500.0" y="0.0"/>
    <node id="m2" x="1800.0" y="0.0"/>
    <node id="m3" x="4000.0" y="0.0"/>
    <node id="r0" x="700.0" y="-120.0"/>
    <node id="r1" x="1300.0" y="-11.25"/>
</nodes>
