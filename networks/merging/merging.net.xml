<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T08:53:53.418221+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="merging.nod.xml"/>
        <edge-files value="merging.edg.xml"/>
        <connection-files value="merging.con.xml"/>
    </input>

    <output>
        <output-file value="merging.net.xml.part"/>
        <output.original-names value="false"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
        <junctions.internal-link-detail value="10"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" junctionLinkDetail="10" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-463.65,-120.00,201.71,0.00" origBoundary="-463.65,-120.00,201.71,0.00" projParameter="!"/>

    <edge id=":M_0" function="internal">
        <lane id=":M_0_0" index="0" speed="20.00" length="15.37" shape="-13.19,-3.53 -11.57,-3.07 -9.94,-2.57 -8.29,-2.04 -6.63,-1.53 -4.97,-1.05 -3.30,-0.63 -1.63,-0.30 0.04,-0.08 1.71,0.00"/>
    </edge>
    <edge id=":M_1" function="internal">
        <lane id=":M_1_0" index="0" speed="20.00" length="15.36" shape="-13.65,0.00 1.71,0.00"/>
    </edge>

    <edge id="main" from="main_start" to="M" priority="2" spreadType="center">
        <lane id="main_0" index="0" speed="20.00" length="450.00" shape="-463.65,0.00 -13.65,0.00"/>
    </edge>
    <edge id="out" from="M" to="out_end" priority="2" spreadType="center">
        <lane id="out_0" index="0" speed="20.00" length="200.00" shape="1.71,0.00 201.71,0.00"/>
    </edge>
    <edge id="ramp" from="ramp_start" to="M" priority="1" spreadType="center">
        <lane id="ramp_0" index="0" speed="20.00" length="449.99" shape="-447.85,-120.00 -13.19,-3.53"/>
    </edge>

    <junction id="M" type="priority" x="0.00" y="0.00" incLanes="ramp_0 main_0" intLanes=":M_0_0 :M_1_0" shape="1.71,1.60 1.71,-1.60 -1.45,-1.72 -3.76,-2.07 -5.63,-2.62 -7.48,-3.32 -9.72,-4.15 -12.77,-5.08 -13.60,-1.99 -13.65,-1.60 -13.65,1.60">
        <request index="0" response="10" foes="10" cont="0"/>
        <request index="1" response="00" foes="01" cont="0"/>
    </junction>
    <junction id="main_start" type="dead_end" x="-463.65" y="0.00" incLanes="" intLanes="" shape="-463.65,1.60 -463.65,-1.60"/>
    <junction id="out_end" type="dead_end" x="201.71" y="0.00" incLanes="out_0" intLanes="" shape="201.71,-1.60 201.71,1.60"/>
    <junction id="ramp_start" type="dead_end" x="-447.85" y="-120.00" incLanes="" intLanes="" shape="-448.26,-118.45 -447.44,-121.55"/>

    <connection from="main" to="out" fromLane="0" toLane="0" via=":M_1_0" dir="s" state="M"/>
    <connection from="ramp" to="out" fromLane="0" toLane="0" via=":M_0_0" dir="s" state="m"/>

    <connection from=":M_0" to="out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":M_1" to="out" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
