<!-- generated from SECTIONS['straight'] of networks/build.py; do not edit by hand: change the table and rerun build.py with its regenerate-sources option -->
<nodes>
    <node id="n0" x="0" y="0" type="priority"/>
    <node id="n1" x="500" y="0" type="priority"/>
    <node id="n2" x="1500" y="0" type="priority"/>
    <node id="n3" x="2500" y="0" type="priority"/>
    <node id="n4" x="4000" y="0" type="priority"/>
</nodes>
