<?xml version="1.0" encoding="UTF-8"?>
<!-- written by networks/make_plain_xml.py -->
<connections>
    <connection from="ring_Se_Ex" to="ring_Ex_Ee" fromLane="0" toLane="0"/>
    <connection from="ring_Se_Ex" to="Eout" fromLane="0" toLane="0"/>
    <connection from="ring_Ex_Ee" to="ring_Ee_Nx" fromLane="0" toLane="0"/>
    <connection from="Ein" to="ring_Ee_Nx" fromLane="0" toLane="0"/>
    <connection from="ring_Ee_Nx" to="ring_Nx_Ne" fromLane="0" toLane="0"/>
    <connection from="ring_Ee_Nx" to="Nout" fromLane="0" toLane="0"/>
    <connection from="ring_Nx_Ne" to="ring_Ne_Wx" fromLane="0" toLane="0"/>
    <connection from="Nin" to="ring_Ne_Wx" fromLane="0" toLane="0"/>
    <connection from="ring_Ne_Wx" to="ring_Wx_We" fromLane="0" toLane="0"/>
    <connection from="ring_Ne_Wx" to="Wout" fromLane="0" toLane="0"/>
    <connection from="ring_Wx_We" to="ring_We_Sx" fromLane="0" toLane="0"/>
    <connection from="Win" to="ring_We_Sx" fromLane="0" toLane="0"/>
    <connection from="ring_We_Sx" to="ring_Sx_Se" fromLane="0" toLane="0"/>
    <connection from="ring_We_Sx" to="Sout" fromLane="0" toLane="0"/>
    <connection from="ring_Sx_Se" to="ring_Se_Ex" fromLane="0" toLane="0"/>
    <connection from="Sin" to="ring_Se_Ex" fromLane="0" toLane="0"/>
</connections>
