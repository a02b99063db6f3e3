<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T08:53:53.564267+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="roundabout.nod.xml"/>
        <edge-files value="roundabout.edg.xml"/>
        <connection-files value="roundabout.con.xml"/>
    </input>

    <output>
        <output-file value="roundabout.net.xml.part"/>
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

    <location netOffset="0.00,0.00" convBoundary="-325.52,-325.52,325.52,325.52" origBoundary="-325.52,-325.52,325.52,325.52" projParameter="!"/>

    <edge id=":Ee_0" function="internal">
        <lane id=":Ee_0_0" index="0" speed="7.78" length="7.62" shape="25.52,7.52 24.60,7.56 23.72,7.69 22.90,7.90 22.13,8.19 21.42,8.57 20.76,9.03 20.15,9.58 19.59,10.21 19.09,10.92"/>
    </edge>
    <edge id=":Ee_1" function="internal">
        <lane id=":Ee_1_0" index="0" speed="11.00" length="8.69" shape="21.80,2.80 21.64,4.08 21.50,5.12 21.36,5.99 21.19,6.74 20.98,7.44 20.68,8.15 20.29,8.93 19.77,9.83 19.09,10.92"/>
    </edge>
    <edge id=":Ex_0" function="internal">
        <lane id=":Ex_0_0" index="0" speed="7.78" length="7.62" shape="19.09,-10.92 19.59,-10.21 20.15,-9.58 20.76,-9.03 21.42,-8.57 22.13,-8.19 22.90,-7.90 23.72,-7.69 24.60,-7.56 25.52,-7.52"/>
    </edge>
    <edge id=":Ex_1" function="internal">
        <lane id=":Ex_1_0" index="0" speed="11.00" length="8.69" shape="19.09,-10.92 19.77,-9.83 20.29,-8.93 20.68,-8.15 20.98,-7.44 21.19,-6.74 21.36,-5.99 21.50,-5.12 21.64,-4.08 21.80,-2.80"/>
    </edge>
    <edge id=":Ne_0" function="internal">
        <lane id=":Ne_0_0" index="0" speed="7.78" length="7.62" shape="-7.52,25.52 -7.56,24.60 -7.69,23.72 -7.90,22.90 -8.19,22.13 -8.57,21.42 -9.03,20.76 -9.58,20.15 -10.21,19.59 -10.92,19.09"/>
    </edge>
    <edge id=":Ne_1" function="internal">
        <lane id=":Ne_1_0" index="0" speed="11.00" length="8.69" shape="-2.80,21.80 -4.08,21.64 -5.12,21.50 -5.99,21.36 -6.74,21.19 -7.44,20.98 -8.15,20.68 -8.93,20.29 -9.83,19.77 -10.92,19.09"/>
    </edge>
    <edge id=":Nx_0" function="internal">
        <lane id=":Nx_0_0" index="0" speed="7.78" length="7.62" shape="10.92,19.09 10.21,19.59 9.58,20.15 9.03,20.76 8.57,21.42 8.19,22.13 7.90,22.90 7.69,23.72 7.56,24.60 7.52,25.52"/>
    </edge>
    <edge id=":Nx_1" function="internal">
        <lane id=":Nx_1_0" index="0" speed="11.00" length="8.69" shape="10.92,19.09 9.83,19.77 8.93,20.29 8.15,20.68 7.44,20.98 6.74,21.19 5.99,21.36 5.12,21.50 4.08,21.64 2.80,21.80"/>
    </edge>
    <edge id=":Se_0" function="internal">
        <lane id=":Se_0_0" index="0" speed="7.78" length="7.62" shape="7.52,-25.52 7.56,-24.60 7.69,-23.72 7.90,-22.90 8.19,-22.13 8.57,-21.42 9.03,-20.76 9.58,-20.15 10.21,-19.59 10.92,-19.09"/>
    </edge>
    <edge id=":Se_1" function="internal">
        <lane id=":Se_1_0" index="0" speed="11.00" length="8.69" shape="2.80,-21.80 4.08,-21.64 5.12,-21.50 5.99,-21.36 6.74,-21.19 7.44,-20.98 8.15,-20.68 8.93,-20.29 9.83,-19.77 10.92,-19.09"/>
    </edge>
    <edge id=":Sx_0" function="internal">
        <lane id=":Sx_0_0" index="0" speed="7.78" length="7.62" shape="-10.92,-19.09 -10.21,-19.59 -9.58,-20.15 -9.03,-20.76 -8.57,-21.42 -8.19,-22.13 -7.90,-22.90 -7.69,-23.72 -7.56,-24.60 -7.52,-25.52"/>
    </edge>
    <edge id=":Sx_1" function="internal">
        <lane id=":Sx_1_0" index="0" speed="11.00" length="8.69" shape="-10.92,-19.09 -9.83,-19.77 -8.93,-20.29 -8.15,-20.68 -7.44,-20.98 -6.74,-21.19 -5.99,-21.36 -5.12,-21.50 -4.08,-21.64 -2.80,-21.80"/>
    </edge>
    <edge id=":We_0" function="internal">
        <lane id=":We_0_0" index="0" speed="7.78" length="7.62" shape="-25.52,-7.52 -24.60,-7.56 -23.72,-7.69 -22.90,-7.90 -22.13,-8.19 -21.42,-8.57 -20.76,-9.03 -20.15,-9.58 -19.59,-10.21 -19.09,-10.92"/>
    </edge>
    <edge id=":We_1" function="internal">
        <lane id=":We_1_0" index="0" speed="11.00" length="8.69" shape="-21.80,-2.80 -21.64,-4.08 -21.50,-5.12 -21.36,-5.99 -21.19,-6.74 -20.98,-7.44 -20.68,-8.15 -20.29,-8.93 -19.77,-9.83 -19.09,-10.92"/>
    </edge>
    <edge id=":Wx_0" function="internal">
        <lane id=":Wx_0_0" index="0" speed="7.78" length="7.62" shape="-19.09,10.92 -19.59,10.21 -20.15,9.58 -20.76,9.03 -21.42,8.57 -22.13,8.19 -22.90,7.90 -23.72,7.69 -24.60,7.56 -25.52,7.52"/>
    </edge>
    <edge id=":Wx_1" function="internal">
        <lane id=":Wx_1_0" index="0" speed="11.00" length="8.69" shape="-19.09,10.92 -19.77,9.83 -20.29,8.93 -20.68,8.15 -20.98,7.44 -21.19,6.74 -21.36,5.99 -21.50,5.12 -21.64,4.08 -21.80,2.80"/>
    </edge>

    <edge id="Ein" from="E_in_end" to="Ee" priority="1" spreadType="center">
        <lane id="Ein_0" index="0" speed="20.00" length="300.00" shape="325.52,7.52 25.52,7.52"/>
    </edge>
    <edge id="Eout" from="Ex" to="E_out_end" priority="1" spreadType="center">
        <lane id="Eout_0" index="0" speed="20.00" length="200.00" shape="25.52,-7.52 225.52,-7.52"/>
    </edge>
    <edge id="Nin" from="N_in_end" to="Ne" priority="1" spreadType="center">
        <lane id="Nin_0" index="0" speed="20.00" length="300.00" shape="-7.52,325.52 -7.52,25.52"/>
    </edge>
    <edge id="Nout" from="Nx" to="N_out_end" priority="1" spreadType="center">
        <lane id="Nout_0" index="0" speed="20.00" length="200.00" shape="7.52,25.52 7.52,225.52"/>
    </edge>
    <edge id="Sin" from="S_in_end" to="Se" priority="1" spreadType="center">
        <lane id="Sin_0" index="0" speed="20.00" length="300.00" shape="7.52,-325.52 7.52,-25.52"/>
    </edge>
    <edge id="Sout" from="Sx" to="S_out_end" priority="1" spreadType="center">
        <lane id="Sout_0" index="0" speed="20.00" length="200.00" shape="-7.52,-25.52 -7.52,-225.52"/>
    </edge>
    <edge id="Win" from="W_in_end" to="We" priority="1" spreadType="center">
        <lane id="Win_0" index="0" speed="20.00" length="300.00" shape="-325.52,-7.52 -25.52,-7.52"/>
    </edge>
    <edge id="Wout" from="Wx" to="W_out_end" priority="1" spreadType="center">
        <lane id="Wout_0" index="0" speed="20.00" length="200.00" shape="-25.52,7.52 -225.52,7.52"/>
    </edge>
    <edge id="ring_Ee_Nx" from="Ee" to="Nx" priority="3" spreadType="center" shape="20.67,7.52 19.94,9.30 19.05,11.00 18.02,12.62 16.85,14.14 15.56,15.56 14.14,16.85 12.62,18.02 11.00,19.05 9.30,19.94 7.52,20.67">
        <lane id="ring_Ee_Nx_0" index="0" speed="11.00" length="11.69" shape="19.09,10.92 18.02,12.62 16.85,14.14 15.56,15.56 14.14,16.85 12.62,18.02 10.92,19.09"/>
    </edge>
    <edge id="ring_Ex_Ee" from="Ex" to="Ee" priority="3" spreadType="center" shape="20.67,-7.52 21.25,-5.69 21.67,-3.82 21.92,-1.92 22.00,0.00 21.92,1.92 21.67,3.82 21.25,5.69 20.67,7.52">
        <lane id="ring_Ex_Ee_0" index="0" speed="11.00" length="5.62" shape="21.80,-2.80 21.92,-1.92 22.00,0.00 21.92,1.92 21.80,2.80"/>
    </edge>
    <edge id="ring_Ne_Wx" from="Ne" to="Wx" priority="3" spreadType="center" shape="-7.52,20.67 -9.30,19.94 -11.00,19.05 -12.62,18.02 -14.14,16.85 -15.56,15.56 -16.85,14.14 -18.02,12.62 -19.05,11.00 -19.94,9.30 -20.67,7.52">
        <lane id="ring_Ne_Wx_0" index="0" speed="11.00" length="11.69" shape="-10.92,19.09 -12.62,18.02 -14.14,16.85 -15.56,15.56 -16.85,14.14 -18.02,12.62 -19.09,10.92"/>
    </edge>
    <edge id="ring_Nx_Ne" from="Nx" to="Ne" priority="3" spreadType="center" shape="7.52,20.67 5.69,21.25 3.82,21.67 1.92,21.92 0.00,22.00 -1.92,21.92 -3.82,21.67 -5.69,21.25 -7.52,20.67">
        <lane id="ring_Nx_Ne_0" index="0" speed="11.00" length="5.62" shape="2.80,21.80 1.92,21.92 0.00,22.00 -1.92,21.92 -2.80,21.80"/>
    </edge>
    <edge id="ring_Se_Ex" from="Se" to="Ex" priority="3" spreadType="center" shape="7.52,-20.67 9.30,-19.94 11.00,-19.05 12.62,-18.02 14.14,-16.85 15.56,-15.56 16.85,-14.14 18.02,-12.62 19.05,-11.00 19.94,-9.30 20.67,-7.52">
        <lane id="ring_Se_Ex_0" index="0" speed="11.00" length="11.69" shape="10.92,-19.09 12.62,-18.02 14.14,-16.85 15.56,-15.56 16.85,-14.14 18.02,-12.62 19.09,-10.92"/>
    </edge>
    <edge id="ring_Sx_Se" from="Sx" to="Se" priority="3" spreadType="center" shape="-7.52,-20.67 -5.69,-21.25 -3.82,-21.67 -1.92,-21.92 0.00,-22.00 1.92,-21.92 3.82,-21.67 5.69,-21.25 7.52,-20.67">
        <lane id="ring_Sx_Se_0" index="0" speed="11.00" length="5.62" shape="-2.80,-21.80 -1.92,-21.92 0.00,-22.00 1.92,-21.92 2.80,-21.80"/>
    </edge>
    <edge id="ring_We_Sx" from="We" to="Sx" priority="3" spreadType="center" shape="-20.67,-7.52 -19.94,-9.30 -19.05,-11.00 -18.02,-12.62 -16.85,-14.14 -15.56,-15.56 -14.14,-16.85 -12.62,-18.02 -11.00,-19.05 -9.30,-19.94 -7.52,-20.67">
        <lane id="ring_We_Sx_0" index="0" speed="11.00" length="11.69" shape="-19.09,-10.92 -18.02,-12.62 -16.85,-14.14 -15.56,-15.56 -14.14,-16.85 -12.62,-18.02 -10.92,-19.09"/>
    </edge>
    <edge id="ring_Wx_We" from="Wx" to="We" priority="3" spreadType="center" shape="-20.67,7.52 -21.25,5.69 -21.67,3.82 -21.92,1.92 -22.00,0.00 -21.92,-1.92 -21.67,-3.82 -21.25,-5.69 -20.67,-7.52">
        <lane id="ring_Wx_We_0" index="0" speed="11.00" length="5.62" shape="-21.80,2.80 -21.92,1.92 -22.00,0.00 -21.92,-1.92 -21.80,-2.80"/>
    </edge>

    <junction id="E_in_end" type="dead_end" x="325.52" y="7.52" incLanes="" intLanes="" shape="325.52,5.92 325.52,9.12"/>
    <junction id="E_out_end" type="dead_end" x="225.52" y="-7.52" incLanes="Eout_0" intLanes="" shape="225.52,-9.12 225.52,-5.92"/>
    <junction id="Ee" type="priority" x="20.67" y="7.52" incLanes="Ein_0 ring_Ex_Ee_0" intLanes=":Ee_0_0 :Ee_1_0" shape="25.52,9.12 25.52,5.92 24.16,5.63 23.72,5.26 23.44,4.75 23.32,4.09 23.35,3.29 20.25,2.31 19.82,5.45 19.57,6.54 19.17,7.58 18.54,8.77 17.59,10.31 20.58,11.53 21.69,10.19 22.44,9.72 23.34,9.39 24.36,9.19">
        <request index="0" response="10" foes="10" cont="0"/>
        <request index="1" response="00" foes="01" cont="0"/>
    </junction>
    <junction id="Ex" type="priority" x="20.67" y="-7.52" incLanes="ring_Se_Ex_0" intLanes=":Ex_0_0 :Ex_1_0" shape="20.25,-2.31 23.35,-3.29 23.44,-4.75 23.72,-5.26 24.16,-5.63 24.76,-5.85 25.52,-5.92 25.52,-9.12 23.34,-9.39 22.44,-9.72 21.69,-10.19 21.07,-10.80 20.58,-11.53 17.59,-10.31 19.17,-7.58 19.57,-6.54 19.82,-5.45 20.02,-4.11">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="N_in_end" type="dead_end" x="-7.52" y="325.52" incLanes="" intLanes="" shape="-5.92,325.52 -9.12,325.52"/>
    <junction id="N_out_end" type="dead_end" x="7.52" y="225.52" incLanes="Nout_0" intLanes="" shape="9.12,225.52 5.92,225.52"/>
    <junction id="Ne" type="priority" x="-7.52" y="20.67" incLanes="Nin_0 ring_Nx_Ne_0" intLanes=":Ne_0_0 :Ne_1_0" shape="-9.12,25.52 -5.92,25.52 -5.63,24.16 -5.26,23.72 -4.75,23.44 -4.09,23.32 -3.29,23.35 -2.31,20.25 -5.45,19.82 -6.54,19.57 -7.58,19.17 -8.77,18.54 -10.31,17.59 -11.53,20.58 -10.19,21.69 -9.72,22.44 -9.39,23.34 -9.19,24.36">
        <request index="0" response="10" foes="10" cont="0"/>
        <request index="1" response="00" foes="01" cont="0"/>
    </junction>
    <junction id="Nx" type="priority" x="7.52" y="20.67" incLanes="ring_Ee_Nx_0" intLanes=":Nx_0_0 :Nx_1_0" shape="5.92,25.52 9.12,25.52 9.39,23.34 9.72,22.44 10.19,21.69 10.80,21.07 11.53,20.58 10.31,17.59 7.58,19.17 6.54,19.57 5.45,19.82 4.11,20.02 2.31,20.25 3.29,23.35 4.75,23.44 5.26,23.72 5.63,24.16 5.85,24.76">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="S_in_end" type="dead_end" x="7.52" y="-325.52" incLanes="" intLanes="" shape="5.92,-325.52 9.12,-325.52"/>
    <junction id="S_out_end" type="dead_end" x="-7.52" y="-225.52" incLanes="Sout_0" intLanes="" shape="-9.12,-225.52 -5.92,-225.52"/>
    <junction id="Se" type="priority" x="7.52" y="-20.67" incLanes="Sin_0 ring_Sx_Se_0" intLanes=":Se_0_0 :Se_1_0" shape="10.31,-17.59 11.53,-20.58 10.19,-21.69 9.72,-22.44 9.39,-23.34 9.19,-24.36 9.12,-25.52 5.92,-25.52 5.63,-24.16 5.26,-23.72 4.75,-23.44 4.09,-23.32 3.29,-23.35 2.31,-20.25 5.45,-19.82 6.54,-19.57 7.58,-19.17 8.77,-18.54">
        <request index="0" response="10" foes="10" cont="0"/>
        <request index="1" response="00" foes="01" cont="0"/>
    </junction>
    <junction id="Sx" type="priority" x="-7.52" y="-20.67" incLanes="ring_We_Sx_0" intLanes=":Sx_0_0 :Sx_1_0" shape="-2.31,-20.25 -3.29,-23.35 -4.75,-23.44 -5.26,-23.72 -5.63,-24.16 -5.85,-24.76 -5.92,-25.52 -9.12,-25.52 -9.39,-23.34 -9.72,-22.44 -10.19,-21.69 -10.80,-21.07 -11.53,-20.58 -10.31,-17.59 -7.58,-19.17 -6.54,-19.57 -5.45,-19.82 -4.11,-20.02">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="W_in_end" type="dead_end" x="-325.52" y="-7.52" incLanes="" intLanes="" shape="-325.52,-5.92 -325.52,-9.12"/>
    <junction id="W_out_end" type="dead_end" x="-225.52" y="7.52" incLanes="Wout_0" intLanes="" shape="-225.52,9.12 -225.52,5.92"/>
    <junction id="We" type="priority" x="-20.67" y="-7.52" incLanes="Win_0 ring_Wx_We_0" intLanes=":We_0_0 :We_1_0" shape="-17.59,-10.31 -20.58,-11.53 -21.69,-10.19 -22.44,-9.72 -23.34,-9.39 -24.36,-9.19 -25.52,-9.12 -25.52,-5.92 -24.16,-5.63 -23.72,-5.26 -23.44,-4.75 -23.32,-4.09 -23.35,-3.29 -20.25,-2.31 -19.82,-5.45 -19.57,-6.54 -19.17,-7.58 -18.54,-8.77">
        <request index="0" response="10" foes="10" cont="0"/>
        <request index="1" response="00" foes="01" cont="0"/>
    </junction>
    <junction id="Wx" type="priority" x="-20.67" y="7.52" incLanes="ring_Ne_Wx_0" intLanes=":Wx_0_0 :Wx_1_0" shape="-20.58,11.53 -17.59,10.31 -19.17,7.58 -19.57,6.54 -19.82,5.45 -20.02,4.11 -20.25,2.31 -23.35,3.29 -23.44,4.75 -23.72,5.26 -24.16,5.63 -24.76,5.85 -25.52,5.92 -25.52,9.12 -23.34,9.39 -22.44,9.72 -21.69,10.19 -21.07,10.80">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>

    <connection from="Ein" to="ring_Ee_Nx" fromLane="0" toLane="0" via=":Ee_0_0" dir="r" state="m" visibility="9.00"/>
    <connection from="Nin" to="ring_Ne_Wx" fromLane="0" toLane="0" via=":Ne_0_0" dir="r" state="m" visibility="9.00"/>
    <connection from="Sin" to="ring_Se_Ex" fromLane="0" toLane="0" via=":Se_0_0" dir="r" state="m" visibility="9.00"/>
    <connection from="Win" to="ring_We_Sx" fromLane="0" toLane="0" via=":We_0_0" dir="r" state="m" visibility="9.00"/>
    <connection from="ring_Ee_Nx" to="Nout" fromLane="0" toLane="0" via=":Nx_0_0" dir="r" state="M"/>
    <connection from="ring_Ee_Nx" to="ring_Nx_Ne" fromLane="0" toLane="0" via=":Nx_1_0" dir="s" state="M"/>
    <connection from="ring_Ex_Ee" to="ring_Ee_Nx" fromLane="0" toLane="0" via=":Ee_1_0" dir="s" state="M"/>
    <connection from="ring_Ne_Wx" to="Wout" fromLane="0" toLane="0" via=":Wx_0_0" dir="r" state="M"/>
    <connection from="ring_Ne_Wx" to="ring_Wx_We" fromLane="0" toLane="0" via=":Wx_1_0" dir="s" state="M"/>
    <connection from="ring_Nx_Ne" to="ring_Ne_Wx" fromLane="0" toLane="0" via=":Ne_1_0" dir="s" state="M"/>
    <connection from="ring_Se_Ex" to="Eout" fromLane="0" toLane="0" via=":Ex_0_0" dir="r" state="M"/>
    <connection from="ring_Se_Ex" to="ring_Ex_Ee" fromLane="0" toLane="0" via=":Ex_1_0" dir="s" state="M"/>
    <connection from="ring_Sx_Se" to="ring_Se_Ex" fromLane="0" toLane="0" via=":Se_1_0" dir="s" state="M"/>
    <connection from="ring_We_Sx" to="Sout" fromLane="0" toLane="0" via=":Sx_0_0" dir="r" state="M"/>
    <connection from="ring_We_Sx" to="ring_Sx_Se" fromLane="0" toLane="0" via=":Sx_1_0" dir="s" state="M"/>
    <connection from="ring_Wx_We" to="ring_We_Sx" fromLane="0" toLane="0" via=":We_1_0" dir="s" state="M"/>

    <connection from=":Ee_0" to="ring_Ee_Nx" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":Ee_1" to="ring_Ee_Nx" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":Ex_0" to="Eout" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":Ex_1" to="ring_Ex_Ee" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":Ne_0" to="ring_Ne_Wx" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":Ne_1" to="ring_Ne_Wx" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":Nx_0" to="Nout" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":Nx_1" to="ring_Nx_Ne" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":Se_0" to="ring_Se_Ex" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":Se_1" to="ring_Se_Ex" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":Sx_0" to="Sout" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":Sx_1" to="ring_Sx_Se" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":We_0" to="ring_We_Sx" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":We_1" to="ring_We_Sx" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":Wx_0" to="Wout" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":Wx_1" to="ring_Wx_We" fromLane="0" toLane="0" dir="s" state="M"/>

    <roundabout nodes="Ee Ex Ne Nx Se Sx We Wx" edges="ring_Ee_Nx ring_Ex_Ee ring_Ne_Wx ring_Nx_Ne ring_Se_Ex ring_Sx_Se ring_We_Sx ring_Wx_We"/>

</net>
