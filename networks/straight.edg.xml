<!-- generated from SECTIONS['straight'] of networks/build.py; do not edit by hand: change the table and rerun build.py with its regenerate-sources option -->
<edges>
    <edge id="e0" from="n0" to="n1" type="highway4"/>
    <edge id="e1" from="n1" to="n2" type="highway4"/>
    <edge id="e2" from="n2" to="n3" type="highway4"/>
    <edge id="e3" from="n3" to="n4" type="highway4"/>
</edges>
