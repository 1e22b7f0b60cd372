<!-- generated from SECTIONS['curved'] of networks/build.py; do not edit by hand: change the table and rerun build.py with its regenerate-sources option -->
<nodes>
    <node id="n0" x="0" y="0" type="priority"/>
    <node id="n1" x="500" y="0" type="priority"/>
    <node id="n2" x="1259.187695" y="547.74211" type="priority"/>
    <node id="n3" x="2018.375391" y="1095.48422" type="priority"/>
    <node id="n4" x="3518.375391" y="1095.48422" type="priority"/>
</nodes>
