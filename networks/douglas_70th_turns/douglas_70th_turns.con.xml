<?xml version="1.0" encoding="UTF-8"?>
<!-- Lane use: lane 0 (curb) through and right, lane 1 through, lane 2 (the bay) left; the
     bay fills from the inner through lane. -->
<connections>
    <connection from="N2Nb" to="N2C" fromLane="0" toLane="0"/>
    <connection from="N2Nb" to="N2C" fromLane="1" toLane="1"/>
    <connection from="N2Nb" to="N2C" fromLane="1" toLane="2"/>
    <connection from="N2C" to="C2W" fromLane="0" toLane="0"/>
    <connection from="N2C" to="C2S" fromLane="0" toLane="0"/>
    <connection from="N2C" to="C2S" fromLane="1" toLane="1"/>
    <connection from="N2C" to="C2E" fromLane="2" toLane="1"/>
    <connection from="S2Sb" to="S2C" fromLane="0" toLane="0"/>
    <connection from="S2Sb" to="S2C" fromLane="1" toLane="1"/>
    <connection from="S2Sb" to="S2C" fromLane="1" toLane="2"/>
    <connection from="S2C" to="C2E" fromLane="0" toLane="0"/>
    <connection from="S2C" to="C2N" fromLane="0" toLane="0"/>
    <connection from="S2C" to="C2N" fromLane="1" toLane="1"/>
    <connection from="S2C" to="C2W" fromLane="2" toLane="1"/>
    <connection from="W2Wb" to="W2C" fromLane="0" toLane="0"/>
    <connection from="W2Wb" to="W2C" fromLane="1" toLane="1"/>
    <connection from="W2Wb" to="W2C" fromLane="1" toLane="2"/>
    <connection from="W2C" to="C2S" fromLane="0" toLane="0"/>
    <connection from="W2C" to="C2E" fromLane="0" toLane="0"/>
    <connection from="W2C" to="C2E" fromLane="1" toLane="1"/>
    <connection from="W2C" to="C2N" fromLane="2" toLane="1"/>
    <connection from="E2Eb" to="E2C" fromLane="0" toLane="0"/>
    <connection from="E2Eb" to="E2C" fromLane="1" toLane="1"/>
    <connection from="E2Eb" to="E2C" fromLane="1" toLane="2"/>
    <connection from="E2C" to="C2N" fromLane="0" toLane="0"/>
    <connection from="E2C" to="C2W" fromLane="0" toLane="0"/>
    <connection from="E2C" to="C2W" fromLane="1" toLane="1"/>
    <connection from="E2C" to="C2S" fromLane="2" toLane="1"/>
</connections>
