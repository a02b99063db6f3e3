<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T08:53:53.710094+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="intersection.nod.xml"/>
        <edge-files value="intersection.edg.xml"/>
        <connection-files value="intersection.con.xml"/>
    </input>

    <output>
        <output-file value="intersection.net.xml.part"/>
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

    <location netOffset="0.00,0.00" convBoundary="-313.60,-313.60,313.60,313.60" origBoundary="-313.60,-313.60,313.60,313.60" projParameter="!"/>

    <edge id=":C_0" function="internal">
        <lane id=":C_0_0" index="0" speed="6.52" length="9.08" shape="-8.00,13.60 -8.07,12.42 -8.28,11.39 -8.62,10.49 -9.11,9.73 -9.73,9.11 -10.49,8.62 -11.39,8.28 -12.42,8.07 -13.60,8.00"/>
    </edge>
    <edge id=":C_1" function="internal">
        <lane id=":C_1_0" index="0" speed="20.00" length="27.20" shape="-4.80,13.60 -4.80,-13.60"/>
    </edge>
    <edge id=":C_2" function="internal">
        <lane id=":C_2_0" index="0" speed="10.39" length="12.11" shape="-1.60,13.60 -1.41,10.41 -0.85,7.60 0.09,5.16 1.40,3.09 2.10,2.39"/>
    </edge>
    <edge id=":C_12" function="internal">
        <lane id=":C_12_0" index="0" speed="10.39" length="12.53" shape="2.10,2.39 3.09,1.40 5.16,0.09 7.60,-0.85 10.41,-1.41 13.60,-1.60"/>
    </edge>
    <edge id=":C_3" function="internal">
        <lane id=":C_3_0" index="0" speed="6.52" length="9.08" shape="13.60,8.00 12.42,8.07 11.39,8.28 10.49,8.62 9.73,9.11 9.11,9.73 8.62,10.49 8.28,11.39 8.07,12.42 8.00,13.60"/>
    </edge>
    <edge id=":C_4" function="internal">
        <lane id=":C_4_0" index="0" speed="20.00" length="27.20" shape="13.60,4.80 -13.60,4.80"/>
    </edge>
    <edge id=":C_5" function="internal">
        <lane id=":C_5_0" index="0" speed="10.39" length="24.64" shape="13.60,1.60 10.41,1.41 7.60,0.85 5.16,-0.09 3.09,-1.40 1.40,-3.09 0.09,-5.16 -0.85,-7.60 -1.41,-10.41 -1.60,-13.60"/>
    </edge>
    <edge id=":C_6" function="internal">
        <lane id=":C_6_0" index="0" speed="6.52" length="9.08" shape="8.00,-13.60 8.07,-12.42 8.28,-11.39 8.62,-10.49 9.11,-9.73 9.73,-9.11 10.49,-8.62 11.39,-8.28 12.42,-8.07 13.60,-8.00"/>
    </edge>
    <edge id=":C_7" function="internal">
        <lane id=":C_7_0" index="0" speed="20.00" length="27.20" shape="4.80,-13.60 4.80,13.60"/>
    </edge>
    <edge id=":C_8" function="internal">
        <lane id=":C_8_0" index="0" speed="10.39" length="12.11" shape="1.60,-13.60 1.41,-10.41 0.85,-7.60 -0.09,-5.16 -1.40,-3.09 -2.10,-2.39"/>
    </edge>
    <edge id=":C_13" function="internal">
        <lane id=":C_13_0" index="0" speed="10.39" length="12.53" shape="-2.10,-2.39 -3.09,-1.40 -5.16,-0.09 -7.60,0.85 -10.41,1.41 -13.60,1.60"/>
    </edge>
    <edge id=":C_9" function="internal">
        <lane id=":C_9_0" index="0" speed="6.52" length="9.08" shape="-13.60,-8.00 -12.42,-8.07 -11.39,-8.28 -10.49,-8.62 -9.73,-9.11 -9.11,-9.73 -8.62,-10.49 -8.28,-11.39 -8.07,-12.42 -8.00,-13.60"/>
    </edge>
    <edge id=":C_10" function="internal">
        <lane id=":C_10_0" index="0" speed="20.00" length="27.20" shape="-13.60,-4.80 13.60,-4.80"/>
    </edge>
    <edge id=":C_11" function="internal">
        <lane id=":C_11_0" index="0" speed="10.39" length="24.64" shape="-13.60,-1.60 -10.41,-1.41 -7.60,-0.85 -5.16,0.09 -3.09,1.40 -1.40,3.09 -0.09,5.16 0.85,7.60 1.41,10.41 1.60,13.60"/>
    </edge>

    <edge id="Ein" from="E_in_end" to="C" priority="1">
        <lane id="Ein_0" index="0" speed="20.00" length="300.00" shape="313.60,8.00 13.60,8.00"/>
        <lane id="Ein_1" index="1" speed="20.00" length="300.00" shape="313.60,4.80 13.60,4.80"/>
        <lane id="Ein_2" index="2" speed="20.00" length="300.00" shape="313.60,1.60 13.60,1.60"/>
    </edge>
    <edge id="Eout" from="C" to="E_out_end" priority="1">
        <lane id="Eout_0" index="0" speed="20.00" length="200.00" shape="13.60,-8.00 213.60,-8.00"/>
        <lane id="Eout_1" index="1" speed="20.00" length="200.00" shape="13.60,-4.80 213.60,-4.80"/>
        <lane id="Eout_2" index="2" speed="20.00" length="200.00" shape="13.60,-1.60 213.60,-1.60"/>
    </edge>
    <edge id="Nin" from="N_in_end" to="C" priority="2">
        <lane id="Nin_0" index="0" speed="20.00" length="300.00" shape="-8.00,313.60 -8.00,13.60"/>
        <lane id="Nin_1" index="1" speed="20.00" length="300.00" shape="-4.80,313.60 -4.80,13.60"/>
        <lane id="Nin_2" index="2" speed="20.00" length="300.00" shape="-1.60,313.60 -1.60,13.60"/>
    </edge>
    <edge id="Nout" from="C" to="N_out_end" priority="2">
        <lane id="Nout_0" index="0" speed="20.00" length="200.00" shape="8.00,13.60 8.00,213.60"/>
        <lane id="Nout_1" index="1" speed="20.00" length="200.00" shape="4.80,13.60 4.80,213.60"/>
        <lane id="Nout_2" index="2" speed="20.00" length="200.00" shape="1.60,13.60 1.60,213.60"/>
    </edge>
    <edge id="Sin" from="S_in_end" to="C" priority="2">
        <lane id="Sin_0" index="0" speed="20.00" length="300.00" shape="8.00,-313.60 8.00,-13.60"/>
        <lane id="Sin_1" index="1" speed="20.00" length="300.00" shape="4.80,-313.60 4.80,-13.60"/>
        <lane id="Sin_2" index="2" speed="20.00" length="300.00" shape="1.60,-313.60 1.60,-13.60"/>
    </edge>
    <edge id="Sout" from="C" to="S_out_end" priority="2">
        <lane id="Sout_0" index="0" speed="20.00" length="200.00" shape="-8.00,-13.60 -8.00,-213.60"/>
        <lane id="Sout_1" index="1" speed="20.00" length="200.00" shape="-4.80,-13.60 -4.80,-213.60"/>
        <lane id="Sout_2" index="2" speed="20.00" length="200.00" shape="-1.60,-13.60 -1.60,-213.60"/>
    </edge>
    <edge id="Win" from="W_in_end" to="C" priority="1">
        <lane id="Win_0" index="0" speed="20.00" length="300.00" shape="-313.60,-8.00 -13.60,-8.00"/>
        <lane id="Win_1" index="1" speed="20.00" length="300.00" shape="-313.60,-4.80 -13.60,-4.80"/>
        <lane id="Win_2" index="2" speed="20.00" length="300.00" shape="-313.60,-1.60 -13.60,-1.60"/>
    </edge>
    <edge id="Wout" from="C" to="W_out_end" priority="1">
        <lane id="Wout_0" index="0" speed="20.00" length="200.00" shape="-13.60,8.00 -213.60,8.00"/>
        <lane id="Wout_1" index="1" speed="20.00" length="200.00" shape="-13.60,4.80 -213.60,4.80"/>
        <lane id="Wout_2" index="2" speed="20.00" length="200.00" shape="-13.60,1.60 -213.60,1.60"/>
    </edge>

    <junction id="C" type="priority" x="0.00" y="0.00" incLanes="Nin_0 Nin_1 Nin_2 Ein_0 Ein_1 Ein_2 Sin_0 Sin_1 Sin_2 Win_0 Win_1 Win_2" intLanes=":C_0_0 :C_1_0 :C_12_0 :C_3_0 :C_4_0 :C_5_0 :C_6_0 :C_7_0 :C_13_0 :C_9_0 :C_10_0 :C_11_0" shape="-9.60,13.60 9.60,13.60 10.04,11.38 10.60,10.60 11.38,10.04 12.38,9.71 13.60,9.60 13.60,-9.60 11.38,-10.04 10.60,-10.60 10.04,-11.38 9.71,-12.38 9.60,-13.60 -9.60,-13.60 -10.04,-11.38 -10.60,-10.60 -11.38,-10.04 -12.38,-9.71 -13.60,-9.60 -13.60,9.60 -11.38,10.04 -10.60,10.60 -10.04,11.38 -9.71,12.38">
        <request index="0"  response="000000000000" foes="000000000000" cont="0"/>
        <request index="1"  response="000000000000" foes="110100010000" cont="0"/>
        <request index="2"  response="000010000000" foes="100010110000" cont="1"/>
        <request index="3"  response="000000000000" foes="000000000000" cont="0"/>
        <request index="4"  response="000010000110" foes="100010000110" cont="0"/>
        <request index="5"  response="010110000100" foes="010110000100" cont="0"/>
        <request index="6"  response="000000000000" foes="000000000000" cont="0"/>
        <request index="7"  response="000000000000" foes="010000110100" cont="0"/>
        <request index="8"  response="000000000010" foes="110000100010" cont="1"/>
        <request index="9"  response="000000000000" foes="000000000000" cont="0"/>
        <request index="10" response="000110000010" foes="000110100010" cont="0"/>
        <request index="11" response="000100010110" foes="000100010110" cont="0"/>
    </junction>
    <junction id="E_in_end" type="dead_end" x="313.60" y="0.00" incLanes="" intLanes="" shape="313.60,0.00 313.60,9.60"/>
    <junction id="E_out_end" type="dead_end" x="213.60" y="0.00" incLanes="Eout_0 Eout_1 Eout_2" intLanes="" shape="213.60,-9.60 213.60,0.00"/>
    <junction id="N_in_end" type="dead_end" x="0.00" y="313.60" incLanes="" intLanes="" shape="0.00,313.60 -9.60,313.60"/>
    <junction id="N_out_end" type="dead_end" x="0.00" y="213.60" incLanes="Nout_0 Nout_1 Nout_2" intLanes="" shape="9.60,213.60 0.00,213.60"/>
    <junction id="S_in_end" type="dead_end" x="0.00" y="-313.60" incLanes="" intLanes="" shape="0.00,-313.60 9.60,-313.60"/>
    <junction id="S_out_end" type="dead_end" x="0.00" y="-213.60" incLanes="Sout_0 Sout_1 Sout_2" intLanes="" shape="-9.60,-213.60 0.00,-213.60"/>
    <junction id="W_in_end" type="dead_end" x="-313.60" y="0.00" incLanes="" intLanes="" shape="-313.60,0.00 -313.60,-9.60"/>
    <junction id="W_out_end" type="dead_end" x="-213.60" y="0.00" incLanes="Wout_0 Wout_1 Wout_2" intLanes="" shape="-213.60,9.60 -213.60,0.00"/>

    <junction id=":C_12_0" type="internal" x="2.10" y="2.39" incLanes=":C_2_0 Sin_1" intLanes=":C_4_0 :C_5_0 :C_7_0 :C_11_0"/>
    <junction id=":C_13_0" type="internal" x="-2.10" y="-2.39" incLanes=":C_8_0 Nin_1" intLanes=":C_1_0 :C_5_0 :C_10_0 :C_11_0"/>

    <connection from="Ein" to="Nout" fromLane="0" toLane="0" via=":C_3_0" dir="r" state="M"/>
    <connection from="Ein" to="Wout" fromLane="1" toLane="1" via=":C_4_0" dir="s" state="m"/>
    <connection from="Ein" to="Sout" fromLane="2" toLane="2" via=":C_5_0" dir="l" state="m"/>
    <connection from="Nin" to="Wout" fromLane="0" toLane="0" via=":C_0_0" dir="r" state="M"/>
    <connection from="Nin" to="Sout" fromLane="1" toLane="1" via=":C_1_0" dir="s" state="M"/>
    <connection from="Nin" to="Eout" fromLane="2" toLane="2" via=":C_2_0" dir="l" state="m"/>
    <connection from="Sin" to="Eout" fromLane="0" toLane="0" via=":C_6_0" dir="r" state="M"/>
    <connection from="Sin" to="Nout" fromLane="1" toLane="1" via=":C_7_0" dir="s" state="M"/>
    <connection from="Sin" to="Wout" fromLane="2" toLane="2" via=":C_8_0" dir="l" state="m"/>
    <connection from="Win" to="Sout" fromLane="0" toLane="0" via=":C_9_0" dir="r" state="M"/>
    <connection from="Win" to="Eout" fromLane="1" toLane="1" via=":C_10_0" dir="s" state="m"/>
    <connection from="Win" to="Nout" fromLane="2" toLane="2" via=":C_11_0" dir="l" state="m"/>

    <connection from=":C_0" to="Wout" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_1" to="Sout" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_2" to="Eout" fromLane="0" toLane="2" via=":C_12_0" dir="l" state="m"/>
    <connection from=":C_12" to="Eout" fromLane="0" toLane="2" dir="l" state="M"/>
    <connection from=":C_3" to="Nout" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_4" to="Wout" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_5" to="Sout" fromLane="0" toLane="2" dir="l" state="M"/>
    <connection from=":C_6" to="Eout" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_7" to="Nout" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_8" to="Wout" fromLane="0" toLane="2" via=":C_13_0" dir="l" state="m"/>
    <connection from=":C_13" to="Wout" fromLane="0" toLane="2" dir="l" state="M"/>
    <connection from=":C_9" to="Sout" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_10" to="Eout" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_11" to="Nout" fromLane="0" toLane="2" dir="l" state="M"/>

</net>
